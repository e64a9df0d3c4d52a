"""The CLI's side of the control socket: one connection, one request at a time."""

from __future__ import annotations

import errno
import itertools
import json
import os
import socket
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

from smactl.config.paths import default_socket_path
from smactl.loop.control.protocol import ControlError, RefusedError


def _closed_unread(reply: Mapping[str, Any]) -> bool:
    """A line the daemon closed the connection with before reading our request."""
    return reply.get("id") is None and reply.get("closed") is True


class ControlClient:
    """The CLI's side: `ControlClient(path).request("set", strain=0.02)` returns the result or
    raises `RefusedError` (the daemon's reason) or `ControlError` (no daemon, timeout)."""

    def __init__(self, path: str | os.PathLike[str] | None = None, timeout: float = 3.0) -> None:
        self.path = Path(path) if path is not None else default_socket_path()
        self.timeout = timeout
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._ids = itertools.count(1)

    def connect(self) -> ControlClient:
        """Open the connection (done by the first request otherwise)."""
        if self._sock is None:
            self._sock = self._open()
        return self

    def _open(self) -> socket.socket:
        """A connected socket. A full accept queue (EAGAIN: many clients connecting at once) is
        waited out within the timeout, so an operator gets in behind a crowd."""
        deadline = time.monotonic() + self.timeout
        while True:
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(self.timeout)
            try:
                s.connect(str(self.path))
                return s
            except OSError as err:
                s.close()
                if err.errno == errno.EAGAIN and time.monotonic() < deadline:
                    time.sleep(0.005)
                    continue
                hint = {
                    errno.ENOENT: "no daemon running (socket missing)",
                    errno.ECONNREFUSED: "no daemon listening (stale socket)",
                    errno.EACCES: "permission denied (are you in the daemon's group?)",
                    errno.EAGAIN: f"the daemon's accept queue stayed full for {self.timeout} s",
                }.get(err.errno or 0, str(err))
                raise ControlError(f"cannot connect to {self.path}: {hint}") from err

    def close(self) -> None:
        """Close the connection."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> ControlClient:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def call(self, request: Mapping[str, Any]) -> dict[str, Any]:
        """Send one request object (an `id` is added if missing); return the whole reply."""
        req = dict(request)
        req.setdefault("id", next(self._ids))
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._exchange(req)
            if not _closed_unread(reply) or time.monotonic() >= deadline:
                return reply
            self.close()  # the daemon never read it (busy, idle): again on a new connection
            time.sleep(0.005)

    def _exchange(self, req: dict[str, Any]) -> dict[str, Any]:
        """Send `req` and read its reply (or the line the daemon closed the connection with)."""
        self._reopen_if_closed()
        sock = self.connect()._sock
        assert sock is not None
        try:
            try:
                sock.sendall(json.dumps(req, allow_nan=False).encode() + b"\n")
            except BrokenPipeError:
                pass  # closed on us: the line saying why may still wait to be read
            while True:
                nl = self._buf.find(b"\n")
                if nl >= 0:
                    line = bytes(self._buf[:nl])
                    del self._buf[: nl + 1]
                    reply = cast("dict[str, Any]", json.loads(line))
                    if reply.get("id") in (req["id"], None):
                        return reply
                    continue  # a reply to an earlier, abandoned request
                chunk = sock.recv(65536)
                if not chunk:
                    raise ControlError("the daemon closed the connection")
                self._buf += chunk
        except TimeoutError as err:
            self.close()
            raise ControlError(f"no reply from {self.path} within {self.timeout} s") from err
        except OSError as err:
            self.close()
            raise ControlError(f"connection to {self.path} failed: {err}") from err

    def _reopen_if_closed(self) -> None:
        """The daemon closes a connection left idle (`[daemon] socket_idle_s`): seen before
        sending (end of file, maybe after the line saying why), it is opened again rather than
        the request sent into it."""
        sock = self._sock
        if sock is None:
            return
        sock.setblocking(False)  # (MSG_DONTWAIT alone: Python would still wait for data)
        try:
            while chunk := sock.recv(65536):
                self._buf += chunk  # replies to abandoned requests, or the closing line
        except BlockingIOError:
            return  # still open
        except OSError:
            pass  # reset: closed as well
        finally:
            sock.settimeout(self.timeout)
        self.close()
        self._buf.clear()

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """Send `{"cmd": cmd, **fields}` (None values left out); the result, or raise."""
        reply = self.call({"cmd": cmd, **{k: v for k, v in fields.items() if v is not None}})
        if not reply.get("ok"):
            raise RefusedError(str(reply.get("reason")), reply)
        return dict(reply.get("result") or {})

    # The CLI's verbs.
    def set(
        self,
        strain: float | None = None,
        actuator: str | None = None,
        current_a: float | None = None,
    ) -> dict[str, Any]:
        """`smactl set STRAIN` (or an open-loop current)."""
        return self.request("set", actuator=actuator, strain=strain, current_a=current_a)

    def traj(self, kind: str, actuator: str | None = None, **params: Any) -> dict[str, Any]:
        """`smactl traj step|sine|ramp|file ...`."""
        return self.request("traj", actuator=actuator, kind=kind, **params)

    def mode(self, mode: str, actuator: str | None = None) -> dict[str, Any]:
        """`smactl mode mpc|pid|open-loop`."""
        return self.request("mode", actuator=actuator, mode=mode)

    def pid(self, actuator: str | None = None, **gains: float) -> dict[str, Any]:
        """`smactl pid --kp ...`: new PID gains (any of kp, ti, td, n_filter, tt), live."""
        return self.request("pid", actuator=actuator, **gains)

    def status(self) -> dict[str, Any]:
        """`smactl status`: the loop's last snapshot and the server's counters."""
        return self.request("status")

    def stop(self, actuator: str | None = None, exit: bool = False) -> dict[str, Any]:
        """`smactl stop`: safe state for one or all actuators (and exit the daemon if asked)."""
        return self.request("stop", actuator=actuator, exit=exit or None)

    def clear(self, actuator: str | None = None, reason: str = "") -> dict[str, Any]:
        """`smactl clear`: ask the loop to clear a latched fault (it decides: see `status`)."""
        return self.request("clear", actuator=actuator, reason=reason or None)

    def reload(self) -> dict[str, Any]:
        """Reload the daemon's config file."""
        return self.request("reload")
