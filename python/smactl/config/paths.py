"""Where the daemon's files go when the config does not say: the control socket and the logs.

Both follow systemd's directories when the daemon runs as the shipped unit
(`RuntimeDirectory=smactl`, `LogsDirectory=smactl`), and a user's own places otherwise; the CLI
uses the same rules to find a running daemon's socket.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path


def default_socket_path(
    env: Mapping[str, str] | None = None, run_dir: Path = Path("/run/smactl")
) -> Path:
    """Where the control socket lives when `[daemon] socket` is not set.

    In order: `$RUNTIME_DIRECTORY/smactl.sock` (systemd's `RuntimeDirectory=smactl`, first entry
    if several); `/run/smactl/smactl.sock` if that directory exists (so a CLI outside the service
    finds the service's socket); `$XDG_RUNTIME_DIR/smactl/smactl.sock` (a user session);
    `/tmp/smactl-UID/smactl.sock` as the last resort.
    """
    env = os.environ if env is None else env
    runtime = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if runtime:
        return Path(runtime) / "smactl.sock"
    if run_dir.is_dir():
        return run_dir / "smactl.sock"
    xdg = env.get("XDG_RUNTIME_DIR", "")
    if xdg:
        return Path(xdg) / "smactl" / "smactl.sock"
    return Path(f"/tmp/smactl-{os.getuid()}") / "smactl.sock"


def default_log_dir(env: Mapping[str, str] | None = None) -> Path:
    """Where MCAP logs go when `[daemon] log_dir` is not set: `$LOGS_DIRECTORY` (systemd's
    `LogsDirectory=smactl`, i.e. /var/log/smactl) or `./smactl-logs` in the working directory."""
    env = os.environ if env is None else env
    logs = env.get("LOGS_DIRECTORY", "").split(":")[0]
    return Path(logs) if logs else Path.cwd() / "smactl-logs"


def default_state_dir(log_dir: Path, env: Mapping[str, str] | None = None) -> Path:
    """Where the daemon keeps what must outlive it (its latched faults) when `[daemon] state_dir`
    is not set: `$STATE_DIRECTORY` (systemd's `StateDirectory=smactl`, i.e. /var/lib/smactl) or
    the log directory."""
    env = os.environ if env is None else env
    state = env.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(state) if state else log_dir
