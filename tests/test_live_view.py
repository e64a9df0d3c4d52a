"""The daemon's live view (`[daemon] live = true`): a real Foxglove WebSocket client (the
`websockets` library speaking the protocol) against the daemon as a subprocess: read-only (no
capability advertised), loopback, the log's topics with the log's schemas and messages, the
events as foxglove.Log on /log."""

from __future__ import annotations

import json
import re
import socket
import struct
import time
from typing import Any

from websockets.sync.client import ClientConnection, connect

from daemon_helpers import DaemonProc, sim_actuator, smactl, thin_config
from smactl.mcaplog import schema_for, validate_message

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _channels(ws: ClientConnection, want: set[str], timeout: float = 30.0) -> dict[str, Any]:
    """The advertised channels by topic, once every topic of `want` is among them."""
    found: dict[str, Any] = {}
    end = time.monotonic() + timeout
    while not want <= set(found):
        assert time.monotonic() < end, sorted(found)
        msg = ws.recv(timeout=max(0.1, end - time.monotonic()))
        if isinstance(msg, str):
            doc = json.loads(msg)
            if doc.get("op") == "advertise":
                found.update({c["topic"]: c for c in doc["channels"]})
    return found


def _messages(ws: ClientConnection, n: int, timeout: float = 30.0) -> list[tuple[int, bytes]]:
    """`n` message-data frames: (subscription id, payload)."""
    out: list[tuple[int, bytes]] = []
    end = time.monotonic() + timeout
    while len(out) < n:
        assert time.monotonic() < end, len(out)
        msg = ws.recv(timeout=max(0.1, end - time.monotonic()))
        if isinstance(msg, bytes) and msg[0] == 0x01:  # MessageData: op, sub id, log time
            sub, _ = struct.unpack_from("<IQ", msg, 1)
            out.append((sub, msg[13:]))
    return out


def test_the_live_view_serves_the_log_read_only_on_loopback(tmp_path, sockdir, model_file):
    sock, port = sockdir / "l.sock", _free_port()
    cfg = thin_config(
        tmp_path / "c.toml",
        sock,
        tmp_path / "logs",
        sim_actuator(model_file),
        period_s=0.03,
        live=True,
        live_port=port,
    )
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        assert d.cli("set", "0.02").returncode == 0
        with connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
            info = json.loads(ws.recv(timeout=30))
            assert info["op"] == "serverInfo" and info["capabilities"] == [], info
            state, log = "/sma/wire1/state", "/log"
            assert d.cli("mode", "pid").returncode == 0  # an event, for /log
            chans = _channels(ws, {state, "/sma/wire1/control", "/loop", "/events", log})
            assert json.loads(chans[state]["schema"]) == schema_for(state)
            assert chans[state]["encoding"] == "json" and chans[log]["schemaName"] == "foxglove.Log"
            subs = [{"id": 1, "channelId": chans[state]["id"]}]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            for sub, payload in _messages(ws, 5):
                assert sub == 1
                validate_message(state, json.loads(payload))  # the log's own form
            ws.send(
                json.dumps(
                    {"op": "subscribe", "subscriptions": [{"id": 2, "channelId": chans[log]["id"]}]}
                )
            )
            assert d.cli("mode", "mpc").returncode == 0
            seen = b""
            end = time.monotonic() + 30
            while b"mode pid -> mpc" not in seen:  # this event, as foxglove.Log
                assert time.monotonic() < end
                seen += b"".join(p for s, p in _messages(ws, 1) if s == 2)
            # Read-only: a client's advertisement is not taken (no ClientPublish).
            ws.send(
                json.dumps(
                    {
                        "op": "advertise",
                        "channels": [
                            {
                                "id": 1,
                                "topic": "/sma/wire1/setpoint",
                                "encoding": "json",
                                "schemaName": "x",
                            }
                        ],
                    }
                )
            )
        a = d.wait_until(d.status()["t"] + 0.3)["actuators"]["wire1"]
        assert a["mode"] == "mpc" and a["fault"] == "none", a  # the advertisement changed nothing
        assert d.stop() == 0
    finally:
        d.kill()
    assert f"live view ws://127.0.0.1:{port}" in d.stderr


def test_a_live_port_in_use_is_a_clear_start_failure(tmp_path, sockdir, model_file):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        sock = sockdir / "p.sock"
        cfg = thin_config(
            tmp_path / "c.toml",
            sock,
            tmp_path / "logs",
            sim_actuator(model_file),
            live=True,
            live_port=port,
        )
        d = DaemonProc(cfg, sock)
        assert d.proc.wait(timeout=60) == 1
        err = d.proc.stderr.read()
    assert f"daemon.live: live view on 127.0.0.1:{port}" in err and "Traceback" not in err
    assert not list((tmp_path / "logs").glob("*.mcap"))  # no log of a run that never ran


def test_the_shipped_layout_is_the_commands_and_names_the_logged_fields(tmp_path):
    from importlib import resources

    from smactl.loop.daemon.live import layout
    from smactl.mcaplog import ACTUATOR_CONTROL, ACTUATOR_STATE, LOOP

    shipped = resources.files("smactl") / "data" / "foxglove-layout.json"
    assert shipped.read_text().strip() == layout(["wire1"])
    doc = json.loads(layout(["a", "b"]))
    paths = re.findall(r'"value": ?"(/[^"]+)"', json.dumps(doc))
    assert paths and {p.split(".")[0] for p in paths} >= {"/sma/a/state", "/sma/b/control"}
    fields = {
        "state": ACTUATOR_STATE["properties"],
        "control": ACTUATOR_CONTROL["properties"],
        "/loop": LOOP["properties"],
    }
    for p in paths:  # every plotted path is a field the log has
        topic, field = p.split(".")
        kind = "/loop" if topic == "/loop" else topic.rsplit("/", 1)[1]
        assert field in fields[kind], p
    r = smactl("foxglove-layout", "-a", "a", "-a", "b")
    assert r.returncode == 0 and json.loads(r.stdout) == doc
