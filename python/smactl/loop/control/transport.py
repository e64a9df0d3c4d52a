"""The control socket's transport: the socket file, and the connections the server thread
serves with one `selectors` loop (so no client can block the control loop).

The socket file is created with mode 0660 (owner and group only) atomically: bound under a
temporary name, chmod-ed, then renamed into place, so it is never reachable with wider
permissions; a live socket of another daemon is refused, a stale one replaced. A request line
is at most `MAX_REQUEST_BYTES`; a longer one gets the `oversize` reply and the connection is
closed once it is sent. A client that does not read its replies is dropped.

No client can lock the operators out (`status` and `stop` always get through):

- a connection with no complete request for `idle_s` (idle, or stuck in a partial line) is
  closed, with a last line saying why;
- when the `MAX_CLIENTS` slots are full, the client idle the longest gives its slot to the
  newcomer if it has been idle `EVICT_IDLE_S`; otherwise the newcomer takes one of the
  `RESERVED_CLIENTS` reserved slots, where the server answers only `status` and `stop`, a
  client is closed after `RESERVED_WAIT_S` without a request, and a newcomer evicts the
  client idle the longest;
- a client is served at most `LINES_PER_TURN` request lines per turn of the loop (one in a
  reserved slot), and is not read while a backlog of its lines waits, so a flooder slows only
  itself.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from smactl.loop.control.protocol import (
    EVICT_IDLE_S,
    LINES_PER_TURN,
    MAX_CLIENTS,
    MAX_LOGGED_REQUEST,
    MAX_PENDING_REPLY_BYTES,
    MAX_REQUEST_BYTES,
    RESERVED_CLIENTS,
    RESERVED_WAIT_S,
    ControlError,
    reply,
)

# -- the socket file ----------------------------------------------------------------------------


#: Longest AF_UNIX socket path in bytes (sun_path is 108 bytes with its NUL).
MAX_SOCKET_PATH_BYTES = 107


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


def check_dir(d: Path) -> None:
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
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise ControlError(
            f"socket path too long for AF_UNIX (max {MAX_SOCKET_PATH_BYTES} bytes): {path}"
        )
    check_dir(path.parent)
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
        sock.listen(socket.SOMAXCONN)  # a crowd waits in the queue rather than being refused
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
    reserved: bool  # in a reserved slot: `status` and `stop` only, a short idle time
    last: float  # monotonic time of the connection or of its last complete request
    turn: int = -1  # the loop's turn its lines were last served in
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    closing: bool = False  # close once outbuf is sent
    uid: int | None = None  # the peer's user (SO_PEERCRED), None if the kernel did not say


def _peer_uid(conn: socket.socket) -> int | None:
    """The connected peer's uid (SO_PEERCRED: pid, uid, gid), None where it cannot be had."""
    try:
        creds = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (OSError, AttributeError):
        return None
    return int(struct.unpack("3i", creds)[1])


#: Connections accepted per turn of the loop: enough to empty a crowded accept queue in a turn
#: or two (an operator waits behind it), a bound on the turn's time all the same.
ACCEPTS_PER_TURN = 64

#: What `Connections` counts, besides the connections accepted.
_COUNTERS = ("connections", "transport_errors", "idle_closed", "evicted", "throttled")


class Connections:
    """The listener and its clients on one selector. Every request line goes to
    `handle(line, reserved) -> reply` (`reserved`: the client is in a reserved slot); the start
    of an oversized one to `oversize(head) -> reply`. `counts` gets the transport's counters
    (`connections` accepted, `idle_closed`, `evicted`, `throttled` turns, `transport_errors`).
    A client is closed after `idle_s` without a complete request (see the module doc)."""

    def __init__(
        self,
        listener: socket.socket,
        handle: Callable[[bytes, bool, int | None], bytes],
        oversize: Callable[[bytes], bytes],
        counts: dict[str, int],
        idle_s: float = 30.0,
    ) -> None:
        self.listener = listener
        self.idle_s = idle_s
        self._handle = handle
        self._oversize_reply = oversize
        self._counts = counts
        for key in _COUNTERS:
            counts.setdefault(key, 0)
        self._sel = selectors.DefaultSelector()
        self._clients: dict[int, _Client] = {}
        self._backlog: set[int] = set()  # clients with complete lines left for a later turn
        self._turn = 0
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
            self._turn += 1
            for key, events in self._sel.select(timeout=self._wait()):
                self._guarded(key.fd, self._event, key, events)
            for fd in list(self._backlog):
                self._guarded(fd, self._serve_backlog, fd)
            self._guarded(-1, self._expire, time.monotonic())

    def _guarded(self, fd: int, step: Callable[..., None], *args: object) -> None:
        """`step(*args)` for the client on `fd` (-1: none); if it fails, drop that client only."""
        try:
            step(*args)
        except Exception:  # one client's failure must not end the thread serving `stop`
            self._counts["transport_errors"] += 1
            client = self._clients.get(fd)
            if client is not None:
                self._drop(client)

    def _wait(self) -> float:
        """How long the selector may wait: not at all with a backlog, else until the next
        deadline (at most 1 s)."""
        if self._backlog:
            return 0.0
        now = time.monotonic()
        nearest = min((self._deadline(c) for c in self._clients.values()), default=now + 1.0)
        return max(0.0, min(1.0, nearest - now))

    def _deadline(self, c: _Client) -> float:
        return c.last + (RESERVED_WAIT_S if c.reserved else self.idle_s)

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

    # -- slots ------------------------------------------------------------------------------

    def _accept(self) -> None:
        """Accept up to `ACCEPTS_PER_TURN` waiting connections."""
        for _ in range(ACCEPTS_PER_TURN):
            try:
                conn, _ = self.listener.accept()
            except OSError:  # BlockingIOError (none left), InterruptedError, a client gone
                return
            self._add(conn)

    def _add(self, conn: socket.socket) -> None:
        conn.setblocking(False)
        self._counts["connections"] += 1
        now = time.monotonic()
        c = _Client(conn, reserved=not self._free_slot(now), last=now, uid=_peer_uid(conn))
        self._clients[conn.fileno()] = c
        self._sel.register(conn, selectors.EVENT_READ, "client")
        # A client sends its request with the connection: serve it now, before newer
        # connections can push it out of a reserved slot.
        self._guarded(conn.fileno(), self._read, c)

    def _free_slot(self, now: float) -> bool:
        """Whether a newcomer gets a slot, making room if a client has idled `EVICT_IDLE_S`;
        if not, it goes to a reserved slot, the oldest reserved one making way if need be."""
        regular = [c for c in self._clients.values() if not c.reserved]
        if len(regular) < MAX_CLIENTS:
            return True
        idlest = min(regular, key=lambda c: c.last)
        if now - idlest.last >= EVICT_IDLE_S:
            idle = f"{now - idlest.last:.0f} s"
            self._close_with(idlest, "evicted", f"closed: idle for {idle} with every slot taken")
            return True
        reserved = [c for c in self._clients.values() if c.reserved]
        if len(reserved) >= RESERVED_CLIENTS:
            oldest = min(reserved, key=lambda c: c.last)
            self._close_with(oldest, "evicted", f"busy: {MAX_CLIENTS} clients connected")
        return False

    def _expire(self, now: float) -> None:
        """Close every client past its deadline (idle, or a partial line for too long)."""
        for c in [c for c in self._clients.values() if self._deadline(c) <= now]:
            if c.reserved:
                self._close_with(c, "idle_closed", f"busy: {MAX_CLIENTS} clients connected")
            else:
                self._close_with(c, "idle_closed", f"idle for {self.idle_s:g} s: closed")

    def _close_with(self, c: _Client, counter: str, reason: str) -> None:
        """Close `c` with a last line saying why (sent if its socket takes it now); `closed`
        in it tells the client that no request after its last reply was read."""
        self._counts[counter] += 1
        with contextlib.suppress(OSError):
            c.sock.send(bytes(c.outbuf) + reply(None, False, reason=reason, closed=True))
        self._drop(c)

    def _drop(self, c: _Client) -> None:
        fd = c.sock.fileno()
        if fd != -1:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(c.sock)
            self._clients.pop(fd, None)
            self._backlog.discard(fd)
        c.sock.close()

    # -- requests ---------------------------------------------------------------------------

    def _read(self, c: _Client) -> None:
        if len(c.inbuf) > MAX_REQUEST_BYTES:
            return  # its backlog first: what it sends meanwhile waits in the kernel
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
        self._serve_lines(c)

    def _serve_backlog(self, fd: int) -> None:
        client = self._clients.get(fd)
        if client is None:
            self._backlog.discard(fd)
        else:
            self._serve_lines(client)

    def _serve_lines(self, c: _Client) -> None:
        """Answer up to `LINES_PER_TURN` complete request lines of `c` (one in a reserved slot:
        a crowd of newcomers costs a turn little); leave the rest for a later turn."""
        if c.turn == self._turn:  # served this turn already (read, then its backlog)
            return
        c.turn = self._turn
        pos, served, limit = 0, 0, 1 if c.reserved else LINES_PER_TURN
        while served < limit and not c.closing:
            nl = c.inbuf.find(b"\n", pos)
            if nl < 0:
                break
            line, pos = bytes(c.inbuf[pos:nl]), nl + 1
            if len(line) > MAX_REQUEST_BYTES:
                self._oversize(c, line[:MAX_LOGGED_REQUEST])
                return
            if not line.strip():
                continue  # blank lines are ignored (and cheap: no copy of the buffer)
            served += 1
            c.last = time.monotonic()
            self._send(c, self._handle(line, c.reserved, c.uid))
            if c.sock.fileno() == -1:
                return  # dropped (it did not read its replies): serve it no further
        del c.inbuf[:pos]
        self._after_turn(c)

    def _after_turn(self, c: _Client) -> None:
        """Note a backlog left for the next turn; refuse a partial line grown too long."""
        fd = c.sock.fileno()
        if b"\n" in c.inbuf and not c.closing:
            if fd not in self._backlog:
                self._counts["throttled"] += 1
            self._backlog.add(fd)
            return
        self._backlog.discard(fd)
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
