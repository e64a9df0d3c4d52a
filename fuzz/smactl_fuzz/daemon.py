"""Target `daemon`: the `protocol` target's request lines sent to a real `smactl run` (a
subprocess on the sim backend, `tests/daemon_helpers.DaemonProc`) over its control socket.

What must hold: every line gets one reply line of JSON with `ok` (a line over the size limit:
a refusal and the connection closed), none takes the daemon or its socket down: after the run
the daemon still answers `status`, and its log holds a `/commands` record of every line sent.

Inputs: `protocol.lines`, with newlines inside a line replaced (one line, one reply), blank lines
left out (the server ignores them) and `stop` never asked to exit the daemon.
"""

from __future__ import annotations

import json
import signal
import socket
import tempfile
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from daemon_helpers import DaemonProc, make_config, write_model
from smactl.control import ControlClient
from smactl.loop.control.protocol import request_text
from smactl.mcaplog import read_log
from smactl_fuzz import protocol
from smactl_fuzz.harness import Report, Target, expect

REPLY_TIMEOUT_S = 10.0


@dataclass
class Setup:
    """The daemon, the folder of its log, a connection to it and what was sent."""

    daemon: DaemonProc
    log_dir: Path
    files: tuple[str, ...]
    conn: socket.socket | None = None
    sent: Counter[str] = field(default_factory=Counter)


@contextmanager
def setup() -> Iterator[Setup]:
    """A daemon with `protocol`'s two actuators on the sim, and `protocol`'s files."""
    with protocol.setup() as p, tempfile.TemporaryDirectory(prefix="smactl-fz-", dir="/tmp") as t:
        d = Path(t)
        model = write_model(d / "model.json")
        acts = [{"name": n, "model": model, **lim} for n, lim in protocol.ACTUATORS.items()]
        config = make_config(
            d / "smactl.toml", socket_path=d / "s.sock", log_dir=d / "logs", actuators=acts
        )
        daemon = DaemonProc(config, d / "s.sock")
        try:
            daemon.wait_ready()
            yield Setup(daemon, d / "logs", p.files)
        finally:
            daemon.kill()


def _sendable(line: bytes) -> bytes | None:
    """The line as sent: one line, not blank, never a `stop` that would end the daemon."""
    line = line.replace(b"\n", b" ")
    if not line.strip():
        return None
    try:
        obj = json.loads(line)
    except (ValueError, RecursionError):
        return line
    if isinstance(obj, dict) and obj.get("cmd") == "stop" and "exit" in obj:
        obj.pop("exit")
        return json.dumps(obj).encode()
    return line


def _connect(s: Setup) -> socket.socket:
    if s.conn is None:
        s.conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.conn.settimeout(REPLY_TIMEOUT_S)
        s.conn.connect(str(s.daemon.socket))
    return s.conn


def _reply(conn: socket.socket) -> bytes:
    data = b""
    while not data.endswith(b"\n"):
        chunk = conn.recv(65536)
        if not chunk:
            break
        data += chunk
    return data


def make_check(s: Setup) -> Any:
    """The check of one line (see the module doc)."""

    def check(raw: bytes) -> str:
        line = _sendable(raw)
        if line is None:
            return "blank, not sent"
        conn = _connect(s)
        conn.sendall(line + b"\n")
        s.sent[request_text(line)] += 1
        data = _reply(conn)
        expect(data.count(b"\n") == 1, f"not one reply line: {data[:200]!r}")
        answer = json.loads(data)
        expect(isinstance(answer.get("ok"), bool), f"reply without ok: {data[:200]!r}")
        if "connection dropped" in str(answer.get("reason")):
            conn.close()
            s.conn = None
        return "accepted" if answer["ok"] else "refused"

    return check


def finish(s: Setup, report: Report) -> None:
    """After the run: the daemon answers `status`, stops cleanly, and logged every line."""
    with ControlClient(s.daemon.socket, timeout=REPLY_TIMEOUT_S) as c:
        expect(c.status()["status"] is not None, "no status after the run")
    expect(s.daemon.proc.poll() is None, "the daemon exited during the run")
    code = s.daemon.stop(signal.SIGTERM)
    expect(code == 0, f"daemon exit code {code}: {s.daemon.stderr[-2000:]}")
    [log] = sorted(s.log_dir.glob("*.mcap"))
    logged = Counter(m["request"] for m in read_log(log, ["/commands"]).topic("/commands"))
    missing = s.sent - logged
    expect(not missing, f"{sum(missing.values())} lines not on /commands: {list(missing)[:3]}")
    report.outcomes["logged on /commands"] = sum(s.sent.values())


def target() -> Target:
    """The `daemon` target."""

    def strategy(s: Setup) -> st.SearchStrategy[list[Any]]:
        return protocol.lines(s.files)

    return Target(
        name="daemon",
        doc=__doc__ or "",
        strategy=strategy,
        make_check=make_check,
        setup=setup,
        finish=finish,
        slow_s=REPLY_TIMEOUT_S,
    )
