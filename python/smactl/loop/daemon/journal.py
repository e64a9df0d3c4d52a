"""The daemon's lines for the journal (stderr under systemd): one per accepted command and one
per fault, besides the start, stop and reload lines the process says itself.

Bounded, so that a client flooding the socket or a fault that flaps cannot flood the journal or
stall the loop on a full pipe: at most `per_s` lines a second, then one line saying how many
were left out. `status` requests are queries, not commands: never journaled.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from smactl.loop.control.commands import RequestRecord
from smactl.runner import FAULT_CODES

#: Longest request quoted in a line (a `traj` table can be a megabyte).
MAX_QUOTED = 160


class Journal:
    """Says command and fault lines through `say`, at most `per_s` a second."""

    def __init__(
        self,
        say: Callable[[str], None],
        per_s: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.say = say
        self.per_s = per_s
        self.clock = clock
        self._second = -1
        self._said = 0
        self._left_out = 0
        self._lock = threading.Lock()  # commands come from the socket's thread

    def command(self, record: RequestRecord) -> None:
        """An accepted request's line (a refused one is in `/commands` and the client's error)."""
        if not record.accepted or record.cmd in (None, "status"):
            return
        text = " ".join(record.request.split())
        if len(text) > MAX_QUOTED:
            text = text[:MAX_QUOTED] + f"... ({len(record.request)} bytes)"
        self._line(f"command {record.cmd}: {text}")

    def observe(self, topic: str, msg: Mapping[str, Any]) -> None:
        """An observer of the run's log (`McapLogger.observers`): the fault events' lines."""
        if topic == "/events":
            self.event(msg)

    def event(self, msg: Mapping[str, Any]) -> None:
        """An `/events` message: a line when it is a fault."""
        code = msg.get("code")
        if code in FAULT_CODES:
            who = msg.get("actuator") or "the DAQ"
            self._line(f"fault {code} on {who}: {msg.get('message', '')}")

    def _line(self, line: str) -> None:
        with self._lock:
            self._count(line)

    def _count(self, line: str) -> None:
        second = int(self.clock())
        if second != self._second:
            if self._left_out:
                self.say(f"({self._left_out} more command/fault line(s) left out)")
            self._second, self._said, self._left_out = second, 0, 0
        if self._said < self.per_s:
            self._said += 1
            self.say(line)
        else:
            self._left_out += 1
