"""Latched faults (issue 17): a fault that puts an actuator in its safe state keeps it there until
a person clears it, as Klipper treats a heater.

A `Latch` records what happened and when; the loop holds the actuator at zero current while it
stands, whatever the readings do, and `clear` is refused while the cause is still present. The
daemon keeps the latches in its state directory, so a crash or a watchdog kill after a fault
does not bring the wire back.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class Latch:
    """One actuator's latched fault: its code and detail, the loop time and the wall clock when
    it latched."""

    code: str
    detail: str
    t: float
    wall_time_s: float

    def refusal(self, name: str) -> tuple[str, str]:
        """The fault the loop reports while the latch stands."""
        return self.code, f"{self.detail} (latched: `smactl clear {name}` once the cause is gone)"

    def to_dict(self) -> dict[str, Any]:
        """For the state file and `status`."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any) -> Latch:
        """From the state file; ValueError for anything that is not a latch."""
        if not isinstance(d, dict):
            raise ValueError(f"a latch is an object, got {type(d).__name__}")
        code, detail = d.get("code"), d.get("detail", "")
        t, wall = d.get("t", math.nan), d.get("wall_time_s", math.nan)
        if not isinstance(code, str) or not code or not isinstance(detail, str):
            raise ValueError("a latch needs a code and a detail (text)")
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in (t, wall)):
            raise ValueError("a latch's t and wall_time_s are numbers")
        return cls(code, detail, float(t), float(wall))
