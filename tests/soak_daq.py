"""The soak's fault-injecting DAQ (`soak_daq:Faulty`): the simulated wire in real time (a hardware
backend, so the daemon latches every fault) with faults switched on and off from outside by
control files, the idea of `broken_daq.Switchable` with more kinds.

A fault is on while the file `CONTROL_DIR/KIND` exists; its text names the actuator it hits
(empty: the first). Kinds and the fault the daemon must answer with (`KINDS`):

- `stale`: the actuator's previous reading again (no new one; the backend's clock moves on)
  -> `sensor_stale`
- `repeat`: the whole previous sample again (a frozen DAQ: its clock stalls too) ->
  `sensor_stale` on every actuator, judged on the daemon's clock
- `frozen`: the actuator's values bit-identical, its time moving on -> `sensor_frozen`
- `nan`: its strain is nan -> `sensor_non_finite`
- `range`: its strain is 0.5 -> `sensor_out_of_range`
- `back`: its reading's time goes back a little every read -> `sensor_clock_backwards`
- `read_error`: `read()` raises `DaqError` -> `daq_error` on every actuator
- `slow`: `read()` takes `slow_s` (longer than the staleness limit) -> `daq_error`
- `command_error`: `command()` raises (the link to the driver is down); the driver's own
  watchdog (`watchdog_s`, the contract of docs/plugins.md) zeroes its outputs -> `daq_error`

Every switch it sees (on or off) is appended to `CONTROL_DIR/journal.jsonl` with the index of
the period it began in (the daemon reads once a period: the n-th `read()` is period n) and the
loop's time then (the sample's time since the first read, the daemon's `t`; a failed read's
period has a time the loop guesses), so the soak finds when each fault really began.
`diagnostics()` shows the currents the simulated driver applies now.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from smactl.daq.base import ActuatorSample, DaqError, Sample
from smactl.daq.sim import SimBackend

#: Each kind: the fault code the daemon answers with, and whether it hits every actuator.
KINDS: dict[str, tuple[str, bool]] = {
    "stale": ("sensor_stale", False),
    "repeat": ("sensor_stale", True),
    "frozen": ("sensor_frozen", False),
    "nan": ("sensor_non_finite", False),
    "range": ("sensor_out_of_range", False),
    "back": ("sensor_clock_backwards", False),
    "read_error": ("daq_error", True),
    "slow": ("daq_error", True),
    "command_error": ("daq_error", True),
}
JOURNAL = "journal.jsonl"


class Faulty:
    """`SimBackend(realtime=True, **sim)` with the faults of the module doc; `slow_s`: how long a
    slow read takes; `watchdog_s`: the simulated driver zeroes its outputs after this long
    without a command reaching it."""

    def __init__(
        self, control_dir: str, slow_s: float = 0.2, watchdog_s: float = 0.1, **sim: Any
    ) -> None:
        self.sim = SimBackend(realtime=True, **sim)
        self.hardware = True
        self.dir = Path(control_dir)
        self.slow_s, self.watchdog_s = slow_s, watchdog_s
        self.names: list[str] = []
        self.last: Sample | None = None
        self.t0: float | None = None
        self.on: dict[str, str] = {}  # kind -> target actuator, as last seen
        self.applied: dict[str, float] = {}
        self.last_delivered = time.monotonic()
        self.back_by = 0.0
        self.reads = 0  # read() calls so far: the daemon's period index

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        self.sim.open(actuators, sensors)
        self.names = list(actuators)
        self.applied = dict.fromkeys(self.names, 0.0)

    # -- the switches ------------------------------------------------------------------------

    def _scan(self) -> list[dict[str, Any]]:
        """Which faults are on now; the changes (their loop time still to be filled in)."""
        now: dict[str, str] = {}
        for kind in KINDS:
            try:
                target = (self.dir / kind).read_text().strip()
            except OSError:
                continue
            now[kind] = target if target in self.names else self.names[0]
        changes = []
        for kind in sorted(set(now) | set(self.on)):
            if now.get(kind) != self.on.get(kind):
                on = kind in now
                target = now[kind] if on else self.on[kind]
                changes.append({"kind": kind, "on": on, "actuator": target})
        if "back" in now and "back" not in self.on:
            self.back_by = 0.0
        self.on = now
        return changes

    def _journal(self, changes: list[dict[str, Any]], t: float) -> None:
        if changes:
            assert self.t0 is not None
            with open(self.dir / JOURNAL, "a") as f:
                for rec in changes:
                    f.write(json.dumps({**rec, "t": t - self.t0, "period": self.reads}) + "\n")

    # -- DaqBackend ----------------------------------------------------------------------------

    def read(self) -> Sample:
        try:
            return self._read()
        finally:
            self.reads += 1

    def _read(self) -> Sample:
        fresh = self.sim.read()
        if self.t0 is None:
            self.t0 = fresh.t
        changes = self._scan()
        self._watchdog()
        if "read_error" in self.on:
            self._journal(changes, fresh.t)
            raise DaqError("soak: injected read failure")
        if "slow" in self.on:
            time.sleep(self.slow_s)
        if "repeat" in self.on and self.last is not None:
            self._journal(changes, self.last.t)
            return self.last
        acts = dict(fresh.actuators)
        prev = self.last.actuators if self.last is not None else acts
        for kind, name in self.on.items():
            acts[name] = self._corrupt(kind, acts[name], prev[name])
        self.last = Sample(fresh.t, acts, fresh.sensors)
        self._journal(changes, fresh.t)
        return self.last

    def _corrupt(self, kind: str, a: ActuatorSample, prev: ActuatorSample) -> ActuatorSample:
        """Actuator reading `a` under fault `kind` (`prev`: what was returned last time)."""
        if kind == "stale":
            return prev
        if kind == "frozen":
            return replace(prev, t=a.t)
        if kind == "nan":
            return replace(a, strain=math.nan)
        if kind == "range":
            return replace(a, strain=0.5)
        if kind == "back":
            self.back_by += 0.002
            return replace(a, t=min(a.t, prev.t) - self.back_by)
        return a

    def command(self, currents: Mapping[str, float]) -> None:
        if "command_error" in self.on:
            raise DaqError("soak: injected command failure (link to the driver down)")
        self.sim.command(currents)
        self.applied.update(currents)
        self.last_delivered = time.monotonic()

    def _watchdog(self) -> None:
        """The simulated driver's own watchdog: no command for `watchdog_s` -> outputs off."""
        if time.monotonic() - self.last_delivered > self.watchdog_s:
            zero = dict.fromkeys(self.names, 0.0)
            self.sim.command(zero)
            self.applied.update(zero)

    def advance(self, dt: float) -> None:
        self.sim.advance(dt)

    def close(self) -> None:
        self.sim.close()
        self.applied = dict.fromkeys(self.names, 0.0)

    def diagnostics(self) -> dict[str, Any]:
        """The currents the simulated driver applies now, and the faults switched on."""
        return {"applied": dict(self.applied), "faults": dict(self.on)}
