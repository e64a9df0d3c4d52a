"""The loop's time and fault tests' DAQ (`test_time_trust`, `test_latch`, `test_heater_checks`):
the real simulated wire inside the product's fault backend (`smactl.daq.fault`), faults switched
on and off with `begin` / `end`, and the loop on the backend's clock (simulated time plus the
delays a slow read injects), so every assertion is in periods, not wall time."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from smactl.daq.fault import FaultBackend
from smactl.runner import ActuatorSpec, ControlLoop

TS = 0.01
STALE = 3 * TS
MODEL = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"


def broken_loop(
    spec: Mapping[str, Any] | None = None, sim: Mapping[str, Any] | None = None, **loop: Any
) -> tuple[ControlLoop, FaultBackend, list[dict[str, Any]]]:
    """One actuator `w` (the package's model, MPC, stale after `STALE`, `spec` more of its
    `ActuatorSpec`) on the simulated wire (`sim`: its options) behind a fault backend, with the
    backend's clock and `loop` more `ControlLoop` options, tracking 3 % strain; the events it
    logs."""
    daq = FaultBackend("sim", sim)
    daq.open(["w"])
    events: list[dict[str, Any]] = []

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        if topic == "/events":
            events.append(dict(msg))

    a = ActuatorSpec("w", MODEL.read_text(), None, "default", "mpc", STALE, **(spec or {}))
    ctl = ControlLoop(daq, [a], TS, log=log, clock=daq.clock, **loop)
    ctl.set_setpoint("w", 0.03)
    return ctl, daq, events


def periods(loop: ControlLoop, n: int) -> list[dict[str, Any]]:
    """`n` periods of actuator `w`'s outputs, time advanced a period after each."""
    out = []
    for _ in range(n):
        out.append(loop.period()["w"])
        loop.advance(TS)
    return out
