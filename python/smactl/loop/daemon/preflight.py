"""What `smactl run` will need from the system, checked by `smactl config check` without
creating or driving anything: a log directory and a state directory it can create or write in
(and no latch file there it could not read), a control socket path it can bind (length,
directory), a built-in backend that constructs, and for the `can` backend a bus that opens.

Each check does what `run` will do in the smallest way that leaves nothing behind: a directory
or file is created under a temporary name and removed at once (as root, permission bits say
nothing: only trying tells whether `/sys` or `/proc` accept it), a CAN bus is opened and shut
down with no frame sent. A daemon already listening on the socket is not a problem here: a
config is checked beside the daemon it is about to be reloaded into.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from smactl.config.problems import Problem
from smactl.config.schema import Config
from smactl.daq.base import DaqError
from smactl.daq.fault import innermost
from smactl.daq.plugins import BUILTIN, PluginError, create_backend
from smactl.loop.control.protocol import ControlError

# transport's own check, imported rather than copied (it also creates a missing directory, so
# it is only called here on one that exists).
from smactl.loop.control.transport import MAX_SOCKET_PATH_BYTES, check_dir
from smactl.loop.daemon import latches


def system_problems(config: Config) -> list[Problem]:
    """Everything `run` would refuse at start about the log directory, the socket and the
    DAQ's bus, as problems naming the key."""
    daemon = config.daemon
    assert daemon.log_dir is not None and daemon.socket is not None
    assert daemon.state_dir is not None
    checked = (log_dir_problem(daemon.log_dir), state_dir_problem(daemon.state_dir))
    problems = [p for p in checked if p is not None]
    problems += socket_problems(daemon.socket)
    name, options, key = innermost(config.daq.backend, config.daq.options)
    if name in BUILTIN:  # smactl's own all the way in (fault backends around a built-in one)
        backend = builtin_backend_problems(config)
        problems += backend
        if name == "can" and not backend:
            problems += can_bus_problems(options, key)
    return problems


def builtin_backend_problems(config: Config) -> list[Problem]:
    """`[daq]` of a built-in backend: it constructs as `run` will construct it (the can
    backend reads its DBC, replay its log). smactl's own constructors touch no hardware; a
    plugin's may, so a plugin is not constructed here."""
    try:
        create_backend(config.daq.backend, config.daq.options)
    except PluginError as err:
        return [Problem("daq", config.daq.backend, str(err))]
    return []


def log_dir_problem(log_dir: Path) -> Problem | None:
    """`daemon.log_dir`: an existing directory a file can be created in, or a missing one that
    can be created (its nearest existing parent takes a new directory)."""
    reason = writable_dir(log_dir)
    return None if reason is None else Problem("daemon.log_dir", str(log_dir), reason)


def state_dir_problem(state_dir: Path) -> Problem | None:
    """`daemon.state_dir`: a directory the latch file can be written in (as `log_dir`), holding
    no latch file that cannot be read (`run` refuses one: it may hide a latched fault)."""
    reason = writable_dir(state_dir)
    if reason is None:
        try:
            latches.load(latches.path_in(state_dir))
        except latches.LatchFileError as err:
            reason = str(err)
    return None if reason is None else Problem("daemon.state_dir", str(state_dir), reason)


def socket_problems(path: Path) -> list[Problem]:
    """`daemon.socket`: short enough for AF_UNIX, in a directory `bind` accepts (see
    `transport.check_dir`) or can create, and not an existing file that is not a socket."""
    out: list[Problem] = []
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        out.append(
            Problem(
                "daemon.socket",
                str(path),
                f"too long for AF_UNIX ({len(os.fsencode(path))} bytes, max "
                f"{MAX_SOCKET_PATH_BYTES})",
            )
        )
    reason = _socket_dir_reason(path.parent)
    if reason is None and os.path.lexists(path) and not stat.S_ISSOCK(path.lstat().st_mode):
        reason = f"{path} exists and is not a socket"
    if reason is not None:
        out.append(Problem("daemon.socket", str(path), reason))
    return out


def _socket_dir_reason(d: Path) -> str | None:
    try:
        exists = d.exists()
    except OSError as err:  # a name too long: `exists` raises it
        return f"cannot reach {d}: {err.strerror or err}"
    if not exists:
        return writable_dir(d)
    try:
        check_dir(d)
    except ControlError as err:
        return str(err)
    return writable_dir(d)


def can_bus_problems(options: Mapping[str, Any], key: str = "daq.options") -> list[Problem]:
    """The `can` backend's `options` (at `key` in the config): its bus opens (and is shut down
    at once)."""
    from smactl.daq.can import probe_bus  # python-can is imported only for a can config

    try:
        probe_bus(options)
    except DaqError as err:
        return [Problem(key, dict(options), str(err))]
    return []


def writable_dir(d: Path) -> str | None:
    """Why `d` cannot be used as a directory to create files in (None: it can): it exists and
    takes a new file, or it is missing and its nearest existing parent takes a new directory.
    Nothing is left behind."""
    parent = d
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a directory"
    try:
        if parent == d:
            fd, name = tempfile.mkstemp(prefix=".smactl-check-", dir=d)
            os.close(fd)
            os.unlink(name)
        else:
            os.rmdir(tempfile.mkdtemp(prefix=".smactl-check-", dir=parent))
    except OSError as err:
        what = "cannot write in it" if parent == d else f"cannot create it in {parent}"
        return f"{what}: {err.strerror or err}"
    return None
