"""Hostile clients of a control socket, for the tests and `benches/bench_socket_abuse.py`: some
hold idle connections, some send half a request and stop, some flood `status` lines; each one
the daemon closes connects again at once (with `reconnect`). All run on one thread
(`Abusers.start`)."""

from __future__ import annotations

import selectors
import socket
import threading
from pathlib import Path

ROLES = ("idle", "partial", "flood")
FLOOD = b'{"cmd": "status"}\n' * 64


class Abusers:
    """`n` hostile clients of the socket at `path`, taking `roles` in turn."""

    def __init__(
        self, path: Path, n: int = 100, roles: tuple[str, ...] = ROLES, reconnect: bool = True
    ) -> None:
        self.path = path
        self.reconnect = reconnect
        self.roles = [roles[i % len(roles)] for i in range(n)]
        self.reconnects = 0
        self._pending: list[str] = []  # roles whose connection failed: tried again next turn
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="abusers", daemon=True)
        self._sel = selectors.DefaultSelector()

    def start(self) -> Abusers:
        """Connect every client (those the daemon refuses keep trying) and start abusing."""
        for role in self.roles:
            self._connect(role)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and close every client."""
        self._stop.set()
        self._thread.join(5)
        for key in list(self._sel.get_map().values()):
            key.fileobj.close()  # type: ignore[union-attr]
        self._sel.close()

    def _connect(self, role: str) -> None:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(0.05)  # the daemon's accept queue may be full: try again on the next turn
        try:
            s.connect(str(self.path))
            if role == "partial":
                s.sendall(b'{"cmd": "set", "actuator": "le')
        except OSError:
            s.close()
            self._pending.append(role)
            return
        s.setblocking(False)
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if role == "flood" else 0)
        self._sel.register(s, events, role)

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, events in self._sel.select(timeout=0.01):
                self._serve(key, events)
            retry, self._pending = self._pending, []
            for role in retry:
                self._connect(role)

    def _serve(self, key: selectors.SelectorKey, events: int) -> None:
        s: socket.socket = key.fileobj  # type: ignore[assignment]
        try:
            if events & selectors.EVENT_READ and not s.recv(65536):
                raise ConnectionResetError  # closed by the daemon
            if events & selectors.EVENT_WRITE:
                s.send(FLOOD)
        except BlockingIOError:
            return
        except OSError:
            self._sel.unregister(s)
            s.close()
            if self.reconnect:
                self.reconnects += 1
                self._connect(key.data)
