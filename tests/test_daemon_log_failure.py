"""A log that stops (issue 17, hole 8 / must 6): the daemon, a real subprocess whose files may
not grow past a size limit (`RLIMIT_FSIZE`, SIGXFSZ ignored: writes fail with EFBIG as on a full
disk), either holds every actuator at zero (`on_log_error = "safe"`) or keeps controlling,
unhealthy (`"continue"`); it says so either way."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import pytest

from daemon_helpers import DaemonProc, sim_actuator, thin_config

#: Bytes the daemon's files may grow to: the log's header and attachments fit, a few seconds of
#: messages do not.
LIMIT = 96 * 1024


def _launcher(config: Path) -> list[str]:
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({LIMIT}, {LIMIT}))\n"
        "from smactl.cli import main\n"
        f"sys.exit(main(['run', '--config', {str(config)!r}]))\n"
    )
    return [sys.executable, "-c", code]


def _wait_log_error(d: DaemonProc, timeout: float = 60.0) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = d.status()
        if st is not None and st["log"]["error"]:
            return st
        time.sleep(0.05)
    raise AssertionError("the log never failed")


def _settled(d: DaemonProc, st: dict[str, Any], periods: int = 5) -> dict[str, Any]:
    """The status a few periods after `st`."""
    return d.wait_until(st["t"] + periods * st["period_s"])


@pytest.mark.parametrize("given", ["safe", "continue", None])
def test_a_stopped_log_is_said_and_safe_unless_told_otherwise(
    tmp_path: Path, sockdir: Path, model_file: Path, given: str | None
) -> None:
    sock, logs = sockdir / "ctl.sock", tmp_path / "logs"
    policy = given or "continue"  # the default on a simulated backend
    daemon: dict[str, Any] = {"period_s": 0.01}
    if given is not None:
        daemon["on_log_error"] = given
    cfg = thin_config(
        tmp_path / "c.toml", sock, logs, sim_actuator(model_file, mode="pid"), **daemon
    )
    d = DaemonProc(cfg, sock, argv=_launcher(cfg))
    try:
        d.wait_ready()
        st = _settled(d, _wait_log_error(d))
        act = st["actuators"]["wire1"]
        assert "EFBIG" in st["log"]["error"] or "too large" in st["log"]["error"].lower()
        assert st["log"]["on_error"] == policy and not st["healthy"]
        if policy == "safe":
            assert act["fault"] == "log_failed" and act["command_a"] == 0.0
            assert "the log stopped" in act["fault_detail"]
        else:
            assert act["fault"] == "none" and act["command_a"] > 0.0
    finally:
        d.stop()
    assert "the log stopped" in d.stderr
    assert ("held at zero current" in d.stderr) == (policy == "safe")
