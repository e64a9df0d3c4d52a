"""The daemon's side of the control socket: `ControlServer`.

A thread serves the socket (`transport.Connections`), so no client can block the control loop.
Every request is decoded (`protocol`) and validated (`requests`: its schema, then against the
config) and answered at once, `{"id", "ok", "result" | "reason"}`; accepted commands go into a
bounded queue that the loop empties each period with `drain()` (never blocking). `status` is
answered from the snapshot the loop last gave to `publish_status()`. Every request, accepted or
refused, is reported to the `on_request` callback (for `/commands`).
"""

from __future__ import annotations

import os
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from smactl.config.schema import Config
from smactl.loop.control.commands import Command, RequestRecord
from smactl.loop.control.protocol import (
    MAX_CLIENTS,
    MAX_REQUEST_BYTES,
    RefusalError,
    decode_request,
    reply,
    request_text,
)
from smactl.loop.control.requests import RequestValidator
from smactl.loop.control.transport import Connections, bind, unlink_if_ours

#: The server's counters (`status`'s `server`); `transport` adds its own.
_COUNTERS = ("requests", "accepted", "refused", "oversize", "callback_errors", "internal_errors")


class ControlServer:
    """The daemon's side of the control socket (see the module doc).

    `on_request(record)` runs on the server thread for every request: keep it quick and
    non-blocking (e.g. `McapLogger.log`). `max_queue` bounds the commands waiting for the loop;
    beyond it requests are refused as busy. A client is closed after `idle_s` without a request
    (default: the config's `[daemon] socket_idle_s`, followed on `update_config`).
    """

    def __init__(
        self,
        config: Config,
        path: str | os.PathLike[str] | None = None,
        *,
        on_request: Callable[[RequestRecord], None] | None = None,
        max_queue: int = 256,
        mode: int = 0o660,
        idle_s: float | None = None,
    ) -> None:
        socket_path = Path(path) if path is not None else config.daemon.socket
        assert socket_path is not None
        self.path: Path = socket_path
        self._validator = RequestValidator(config)
        self._on_request = on_request
        self._max_queue = max_queue
        self._mode = mode
        self._idle_s = idle_s
        self._queue: deque[Command] = deque()
        self._status: Mapping[str, Any] | None = None
        self._conns: Connections | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._inode: tuple[int, int] | None = None
        self.counts = dict.fromkeys(_COUNTERS, 0)

    # -- the loop's side -------------------------------------------------------------------

    def drain(self) -> list[Command]:
        """Every command accepted since the previous call, oldest first. Never blocks."""
        out = []
        while True:
            try:
                out.append(self._queue.popleft())
            except IndexError:
                return out

    def publish_status(self, status: Mapping[str, Any]) -> None:
        """Give the server the snapshot `status` answers with (a fresh dict each time; the
        server only reads it)."""
        self._status = status

    def update_config(self, config: Config) -> None:
        """Validate later requests against `config` (after a reload)."""
        self._validator = RequestValidator(config)
        if self._conns is not None and self._idle_s is None:
            self._conns.idle_s = config.daemon.socket_idle_s

    # -- lifecycle -------------------------------------------------------------------------

    def start(self) -> ControlServer:
        """Bind the socket and start serving."""
        listener, self._inode = bind(self.path, self._mode)
        idle_s = (
            self._idle_s
            if self._idle_s is not None
            else self._validator.config.daemon.socket_idle_s
        )
        self._conns = Connections(listener, self._handle, self._oversize, self.counts, idle_s)
        self._thread = threading.Thread(
            target=self._conns.serve, args=(self._stop,), name="control-socket", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, close every connection and remove the socket file (if still ours).
        Idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        conns, self._conns = self._conns, None
        if conns is None:
            return
        conns.wake()
        if self._thread is not None:
            self._thread.join(timeout=5)
        conns.drop_all()
        conns.listener.close()
        unlink_if_ours(self.path, self._inode)
        conns.close()

    def __enter__(self) -> ControlServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> dict[str, Any]:
        """Request counters and the clients connected now."""
        clients = len(self._conns) if self._conns is not None else 0
        return {**self.counts, "clients": clients, "queued": len(self._queue)}

    # -- on the server thread --------------------------------------------------------------

    def _record(self, record: RequestRecord) -> None:
        if self._on_request is None:
            return
        try:
            self._on_request(record)
        except Exception:  # the callback's failure must not take the server down
            self.counts["callback_errors"] += 1

    def _oversize(self, head: bytes) -> bytes:
        """The reply to a line longer than `MAX_REQUEST_BYTES` (the connection then closes)."""
        self.counts["oversize"] += 1
        reason = f"request larger than {MAX_REQUEST_BYTES} bytes: connection dropped"
        self._record(RequestRecord(request_text(head), False, reason))
        self.counts["requests"] += 1
        self.counts["refused"] += 1
        return reply(None, False, reason=reason)

    def _handle(self, line: bytes, reserved: bool = False, uid: int | None = None) -> bytes:
        """One request line -> one reply line; report it. Never raises: an unforeseen error in
        one request is answered as an internal error, so the thread that serves `stop` lives.
        `reserved`: from a client in a reserved slot (every slot is taken), where only `status`
        and `stop` are served; `uid`: the peer's."""
        self.counts["requests"] += 1
        record = RequestRecord(request_text(line), False, None)
        try:
            obj, rid, cmd = decode_request(line)
            record = replace(record, id=rid, cmd=cmd)
            if reserved and cmd not in ("status", "stop"):
                raise RefusalError(f"busy: {MAX_CLIENTS} clients connected (only status and stop)")
            out, record = self._answer(obj, record, uid)
        except RefusalError as refused:
            out, record = self._refusal(record, refused.reason)
        except Exception as err:  # a bug here must not end the socket thread
            self.counts["internal_errors"] += 1
            out, record = self._refusal(record, f"internal error: {type(err).__name__}")
        self._record(record)
        return out

    def _refusal(self, record: RequestRecord, reason: str) -> tuple[bytes, RequestRecord]:
        self.counts["refused"] += 1
        return reply(record.id, False, reason=reason), replace(record, reason=reason)

    def _answer(
        self, obj: Mapping[str, Any], record: RequestRecord, uid: int | None
    ) -> tuple[bytes, RequestRecord]:
        """The accepted request's reply and record (`RefusalError` if refused)."""
        result = self._result(obj, record.cmd, uid)
        self.counts["accepted"] += 1
        record = replace(record, accepted=True)
        try:
            return reply(record.id, True, result=result), record
        except (TypeError, ValueError) as err:  # a status snapshot that is not JSON
            return reply(record.id, False, reason=f"status is not serialisable: {err}"), record

    def _result(self, obj: Mapping[str, Any], cmd: str | None, uid: int | None) -> dict[str, Any]:
        """The accepted request's result: the status, or the command queued for the loop."""
        command = self._validator.command(obj, uid)
        if command is None:  # status
            return {"status": self._status, "server": self.stats()}
        if len(self._queue) >= self._max_queue:
            raise RefusalError(f"busy: {len(self._queue)} commands wait for the loop")
        self._queue.append(command)
        result: dict[str, Any] = {"queued": cmd}
        if getattr(command, "actuator", None) is not None:
            result["actuator"] = command.actuator  # type: ignore[union-attr]
        return result
