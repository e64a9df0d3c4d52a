"""The control socket's transport: the socket file, and the connections the server thread
serves with one `selectors` loop (so no client can block the control loop).

The socket file is created with mode 0660 (owner and group only) atomically: bound under a
temporary name, chmod-ed, then renamed into place, so it is never reachable with wider
permissions; a live socket of another daemon is refused, a stale one replaced. A request line
is at most `MAX_REQUEST_BYTES`; a longer one gets the `oversize` reply and the connection is
closed once it is sent. A client that does not read its replies is dropped.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import stat
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from smactl.loop.control.protocol import (
    MAX_CLIENTS,
    MAX_LOGGED_REQUEST,
    MAX_PENDING_REPLY_BYTES,
    MAX_REQUEST_BYTES,
    ControlError,
    reply,
)

# -- the socket file ----------------------------------------------------------------------------


def dir_refusal(mode: int, owner: int, euid: int) -> str | None:
    """Why a directory (its `st_mode` and `st_uid`) may not hold the control socket of a daemon
    running as `euid`; None if it may.

    Whoever owns the directory, or may write to it, can replace the socket with their own and
    pose as the daemon to every operator (answer `status`, swallow `stop`). So it must belong to
    the daemon's user or to root, and be writable by its owner only: no exception for a sticky
    directory such as /tmp (the default path is a private `/tmp/smactl-UID` for that reason)."""
    if not stat.S_ISDIR(mode):
        return "is not a directory"
    if owner not in (euid, 0):
        return f"belongs to uid {owner}, not to this daemon's user ({euid}) or root"
    if mode & stat.S_IWOTH:
        return "is world-writable"
    if mode & stat.S_IWGRP:
        return "is group-writable"
    return None


def _check_dir(d: Path) -> None:
    """Create the socket's directory (0750), or check an existing one (`dir_refusal`)."""
    try:
        try:
            d.mkdir(parents=True, mode=0o750)
        except FileExistsError:
            pass  # checked below, like any existing one (someone may have made it just now)
        st = d.stat()
    except OSError as err:  # e.g. under /sys, or a parent we may not search
        raise ControlError(f"cannot create or reach the socket's directory {d}: {err}") from err
    why = dir_refusal(st.st_mode, st.st_uid, os.geteuid())
    if why is not None:
        raise ControlError(f"{d} {why}: refusing to put the control socket there")


def _refuse_live(path: Path) -> None:
    """`ControlError` if `path` is not a socket, or another daemon listens on it."""
    if not stat.S_ISSOCK(path.lstat().st_mode):
        raise ControlError(f"{path} exists and is not a socket")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.settimeout(0.5)
        probe.connect(str(path))
    except OSError:
        pass  # stale: nobody listens; replaced by the caller
    else:
        raise ControlError(f"another smactl daemon is listening on {path}")
    finally:
        probe.close()


def bind(path: Path, mode: int) -> tuple[socket.socket, tuple[int, int]]:
    """The listening socket at `path` with permissions `mode`, and the file's (device, inode)
    so that only this file is removed at the end."""
    if len(os.fsencode(path)) > 107:
        raise ControlError(f"socket path too long for AF_UNIX (max 107 bytes): {path}")
    _check_dir(path.parent)
    if path.exists() or path.is_symlink():
        _refuse_live(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(tmp))
        os.chmod(tmp, mode)
        os.rename(tmp, path)
        sock.listen(MAX_CLIENTS)
    except OSError as err:
        sock.close()
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise ControlError(f"cannot create the control socket {path}: {err}") from err
    st = path.stat()
    return sock, (st.st_dev, st.st_ino)


def unlink_if_ours(path: Path, inode: tuple[int, int] | None) -> None:
    """Remove the socket file unless another process has replaced it since."""
    with contextlib.suppress(OSError):
        st = path.stat()
        if (st.st_dev, st.st_ino) == inode:
            path.unlink()


# -- the connections ----------------------------------------------------------------------------


@dataclass(slots=True)
class _Client:
    sock: socket.socket
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    closing: bool = False  # close once outbuf is sent


class Connections:
    """The listener and its clients on one selector. Every request line goes to
    `handle(line) -> reply`; the start of an oversized one to `oversize(head) -> reply`.
    `counts["connections"]` counts the connections accepted."""

    def __init__(
        self,
        listener: socket.socket,
        handle: Callable[[bytes], bytes],
        oversize: Callable[[bytes], bytes],
        counts: dict[str, int],
    ) -> None:
        self.listener = listener
        self._handle = handle
        self._oversize_reply = oversize
        self._counts = counts
        for key in ("connections", "transport_errors"):
            counts.setdefault(key, 0)
        self._sel = selectors.DefaultSelector()
        self._clients: dict[int, _Client] = {}
        self._wake_r, self._wake_w = socket.socketpair()
        listener.setblocking(False)
        self._sel.register(listener, selectors.EVENT_READ, "listen")
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")

    def __len__(self) -> int:
        return len(self._clients)

    def serve(self, stop: threading.Event) -> None:
        """The server thread's loop, until `stop` is set (and `wake` called)."""
        while not stop.is_set():
            for key, events in self._sel.select(timeout=1.0):
                try:
                    self._event(key, events)
                except Exception:  # one client's failure must not end the thread serving `stop`
                    self._counts["transport_errors"] += 1
                    client = self._clients.get(key.fd)
                    if client is not None and client.sock is key.fileobj:
                        self._drop(client)

    def _event(self, key: selectors.SelectorKey, events: int) -> None:
        if key.data == "listen":
            self._accept()
        elif key.data == "wake":
            with contextlib.suppress(OSError):
                self._wake_r.recv(64)
        else:
            client = self._clients.get(key.fd)
            if client is None:
                return
            if events & selectors.EVENT_READ:
                self._read(client)
            if events & selectors.EVENT_WRITE and client.sock.fileno() != -1:
                self._write(client)

    def wake(self) -> None:
        """End the selector's wait at once (for a stop)."""
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def drop_all(self) -> None:
        """Close every client connection."""
        for c in list(self._clients.values()):
            self._drop(c)

    def close(self) -> None:
        """Close the selector and the wake-up pair (after `drop_all`; the listener is the
        caller's)."""
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def _accept(self) -> None:
        try:
            conn, _ = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        conn.setblocking(False)
        self._counts["connections"] += 1
        if len(self._clients) >= MAX_CLIENTS:
            with contextlib.suppress(OSError):
                conn.send(reply(None, False, reason=f"busy: {MAX_CLIENTS} clients connected"))
            conn.close()
            return
        c = _Client(conn)
        self._clients[conn.fileno()] = c
        self._sel.register(conn, selectors.EVENT_READ, "client")

    def _drop(self, c: _Client) -> None:
        fd = c.sock.fileno()
        if fd != -1:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(c.sock)
            self._clients.pop(fd, None)
        c.sock.close()

    def _read(self, c: _Client) -> None:
        try:
            data = c.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        if not data:
            self._drop(c)
            return
        if c.closing:
            return  # ignore anything after an oversized request
        c.inbuf += data
        while True:
            nl = c.inbuf.find(b"\n")
            if nl < 0:
                break
            line = bytes(c.inbuf[:nl])
            del c.inbuf[: nl + 1]
            if len(line) > MAX_REQUEST_BYTES:
                self._oversize(c, line[:MAX_LOGGED_REQUEST])
                return
            if line.strip():
                self._send(c, self._handle(line))
                if c.sock.fileno() == -1:
                    return  # dropped (it did not read its replies): serve it no further
        if len(c.inbuf) > MAX_REQUEST_BYTES:
            self._oversize(c, bytes(c.inbuf[:MAX_LOGGED_REQUEST]))

    def _oversize(self, c: _Client, head: bytes) -> None:
        data = self._oversize_reply(head)
        c.inbuf.clear()
        c.closing = True
        self._send(c, data)

    def _send(self, c: _Client, data: bytes) -> None:
        c.outbuf += data
        if len(c.outbuf) > MAX_PENDING_REPLY_BYTES:
            self._drop(c)  # a client that never reads its replies
            return
        self._write(c)

    def _write(self, c: _Client) -> None:
        if c.sock.fileno() == -1:
            return
        try:
            while c.outbuf:
                n = c.sock.send(c.outbuf)
                del c.outbuf[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(c)
            return
        want = selectors.EVENT_READ | (selectors.EVENT_WRITE if c.outbuf else 0)
        with contextlib.suppress(KeyError, ValueError):
            self._sel.modify(c.sock, want, "client")
        if c.closing and not c.outbuf:
            with contextlib.suppress(OSError):
                c.sock.shutdown(socket.SHUT_WR)
            self._drop(c)
