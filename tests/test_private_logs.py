"""The logs are never readable or writable by other users (issue 17, must 10): under umask 0 a
log file is 0640 and every folder made for it 0750, through `McapLogger` and through the real
daemon (a subprocess started with umask 0); a log is still never overwritten."""

from __future__ import annotations

import os
import shutil
import stat
import sys
from pathlib import Path

import pytest

from daemon_helpers import DaemonProc, make_config
from daemon_logs import only_log
from smactl.mcaplog import McapLogger, read_log, run_log_path


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_logger_files_and_folders_are_private_under_umask_0(tmp_path: Path):
    old = os.umask(0)
    try:
        path = run_log_path(tmp_path / "a" / "b" / "logs")
        with McapLogger(path) as log:
            log.log("/events", {"t": 0.0, "level": "info", "code": "x", "message": "m"})
        direct = tmp_path / "c" / "d" / "direct.mcap"  # the sink makes its own folder too
        McapLogger(direct).close()
    finally:
        os.umask(old)
    assert [_mode(p) for p in (path, direct)] == [0o640, 0o640]
    for d in ("a", "a/b", "a/b/logs", "c", "c/d"):
        assert _mode(tmp_path / d) == 0o750, d
    assert read_log(path).complete
    with pytest.raises(FileExistsError):
        McapLogger(path)  # never overwritten


def test_daemon_log_is_private_under_umask_0(tmp_path: Path):
    sock_dir = Path(f"/tmp/smactl-m-{os.getpid()}-{tmp_path.name[-12:]}")
    log_dir = tmp_path / "new" / "logs"
    config = make_config(
        tmp_path / "smactl.toml",
        socket_path=sock_dir / "s.sock",
        log_dir=log_dir,
        actuators=[{"name": "wire1", "mode": "pid", "setpoint": 0.02}],
        period_s=0.01,
    )
    run = [sys.executable, "-m", "smactl.cli", "run", "--config", str(config)]
    script = "import os, sys; os.umask(0); os.execv(sys.argv[1], sys.argv[1:])"
    daemon = DaemonProc(config, sock_dir / "s.sock", argv=[sys.executable, "-c", script, *run])
    try:
        daemon.wait_ready()
        assert daemon.stop() == 0, daemon.stderr
    finally:
        daemon.kill()
        shutil.rmtree(sock_dir, ignore_errors=True)
    assert _mode(only_log(log_dir)) == 0o640
    assert _mode(log_dir) == 0o750 and _mode(log_dir.parent) == 0o750
