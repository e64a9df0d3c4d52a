"""The daemon's loop timing with the live view off, and on with a Foxglove client subscribed to
every topic, side by side in the same run (alternating, `--pairs` of each): the daemon as a
subprocess on the simulated wire, a sine trajectory, then `/loop`'s lateness and step time read
back from each run's log.

    python benches/bench_live_view.py [--seconds 30] [--pairs 2] [--period 0.03]

Needs the `live` extra (foxglove-sdk) and `websockets`. The issue's claim: loop timing
unchanged with a client connected (docs/benchmarks.md has the figures).
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

from smactl.config.models import default_model_path
from smactl.mcaplog import read_log

import tests_path  # noqa: F401  (tests/ on the path: the daemon helpers)

# isort: split
from daemon_helpers import DaemonProc, sim_actuator, thin_config
from daemon_logs import only_log


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _client(port: int, stop: threading.Event, counts: list[int]) -> None:
    """Subscribes to every channel advertised and counts the messages until `stop`."""
    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        next_id = 1
        while not stop.is_set():
            try:
                msg = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc.get("op") == "advertise":
                    subs = []
                    for c in doc["channels"]:
                        subs.append({"id": next_id, "channelId": c["id"]})
                        next_id += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                counts[0] += 1


def _run(tmp: Path, k: int, live: bool, seconds: float, period: float) -> dict[str, float]:
    sock, logs, port = tmp / f"s{k}.sock", tmp / f"logs{k}", _free_port()
    act = sim_actuator(default_model_path())
    daemon = {"period_s": period, **({"live": True, "live_port": port} if live else {})}
    cfg = thin_config(tmp / f"c{k}.toml", sock, logs, act, **daemon)
    d = DaemonProc(cfg, sock)
    stop, counts = threading.Event(), [0]
    client = threading.Thread(target=_client, args=(port, stop, counts)) if live else None
    try:
        d.wait_ready()
        d.cli("traj", "sine", "--offset", "0.02", "--amplitude", "0.01", "--freq", "0.1")
        if client:
            client.start()
        time.sleep(seconds)
        stop.set()
        if client:
            client.join()
        d.stop()
    finally:
        d.kill()
    loop = read_log(only_log(logs)).topic("/loop")[10:]  # past the start
    late = np.array([m["lateness_us"] for m in loop])
    step = np.array([m["step_us"] for m in loop])
    return {
        "periods": len(loop),
        "late_p50": float(np.percentile(late, 50)),
        "late_p99": float(np.percentile(late, 99)),
        "step_p50": float(np.percentile(step, 50)),
        "step_p99": float(np.percentile(step, 99)),
        "overruns": float(sum(bool(m["overrun"]) for m in loop)),
        "client_msgs": counts[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--period", type=float, default=0.03)
    a = ap.parse_args()
    rows: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.pairs):
            for live in (False, True):
                rows[live].append(_run(Path(tmp), 2 * k + live, live, a.seconds, a.period))
    keys = ["periods", "late_p50", "late_p99", "step_p50", "step_p99", "overruns", "client_msgs"]
    print(f"{'live view':<22}" + "".join(f"{k:>12}" for k in keys))
    for live, label in ((False, "off"), (True, "on, client on all")):
        med = {k: statistics.median(r[k] for r in rows[live]) for k in keys}
        print(f"{label:<22}" + "".join(f"{med[k]:12.0f}" for k in keys))
    print(
        f"(medians of {a.pairs} run(s) of {a.seconds:g} s each, period {a.period * 1e3:g} ms; us)"
    )


if __name__ == "__main__":
    main()
