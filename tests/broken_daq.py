"""A DAQ that breaks the way real ones do, around the real simulated wire, and a clock the test
moves: for the loop's time and fault tests (`test_time_trust`, `test_latch`), where every
assertion is in periods, not wall time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from smactl.daq.base import Sample
from smactl.daq.sim import SimBackend
from smactl.runner import ActuatorSpec, ControlLoop

TS = 0.01
STALE = 3 * TS
MODEL = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"


class Clock:
    """The loop's monotonic clock, moved by the test (and by slow backends)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Broken:
    """`SimBackend` with one fault switched on at will: `repeat` returns the previous sample
    again (a frozen DAQ), `back_s` moves the backend's clock back, `frozen` keeps the values
    but moves the time on, `slow_s` makes `read()` take that long on the loop's clock,
    `fail_command` makes `command()` raise (`fail_zero`: a zero command too), `volts_scale`
    scales the measured voltage (an open or shorted wire), `open_heater` takes every command
    and lets no current through, `measured_c` is what a wire thermometer reads."""

    hardware = True

    def __init__(self, clock: Clock) -> None:
        self.sim = SimBackend()
        self.clock = clock
        self.repeat = self.frozen = self.fail_command = self.fail_zero = False
        self.open_heater = False
        self.back_s = self.slow_s = 0.0
        self.volts_scale = 1.0
        self.measured_c: float | None = None
        self.last: Sample | None = None
        self.commands: list[dict[str, float]] = []

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        self.sim.open(actuators, sensors)

    def read(self) -> Sample:
        self.clock.now += self.slow_s
        if self.repeat and self.last is not None:
            return self.last
        s = self.sim.read()
        acts = dict(s.actuators)
        if self.frozen and self.last is not None:
            acts = {n: replace(self.last.actuators[n], t=a.t) for n, a in acts.items()}
        t = s.t
        if self.volts_scale != 1.0:  # an open (>1) or shorted (<1) wire: V/I off its band
            k = self.volts_scale
            acts = {n: replace(a, voltage_v=a.voltage_v * k) for n, a in acts.items()}
        if self.measured_c is not None:  # a wire thermometer reading this
            acts = {n: replace(a, temperature_measured_c=self.measured_c) for n, a in acts.items()}
        if self.back_s:  # the backend's clock jumps back: its sample's time and every reading's
            acts = {n: replace(a, t=a.t - self.back_s) for n, a in acts.items()}
            t -= self.back_s
        self.last = Sample(t, acts, s.sensors)
        return self.last

    def command(self, currents: Mapping[str, float]) -> None:
        zero = all(v == 0.0 for v in currents.values())
        if self.fail_command and (self.fail_zero or not zero):
            raise OSError("driver gone")
        self.commands.append(dict(currents))
        # An open heater: the command is taken, no current reaches the wire.
        self.sim.command(dict.fromkeys(currents, 0.0) if self.open_heater else currents)

    def advance(self, dt: float) -> None:
        self.sim.advance(dt)
        self.clock.now += dt

    def close(self) -> None:
        self.sim.close()


def broken_loop(
    spec: Mapping[str, Any] | None = None, **loop: Any
) -> tuple[ControlLoop, Broken, list[dict[str, Any]]]:
    """One actuator `w` (the package's model, MPC, stale after `STALE`, `spec` more of its
    `ActuatorSpec`) on a `Broken` DAQ, with the loop's clock and `loop` more `ControlLoop`
    options, tracking 3 % strain; the events it logs."""
    clock = Clock()
    daq = Broken(clock)
    daq.open(["w"])
    events: list[dict[str, Any]] = []

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        if topic == "/events":
            events.append(dict(msg))

    a = ActuatorSpec("w", MODEL.read_text(), None, "default", "mpc", STALE, **(spec or {}))
    ctl = ControlLoop(daq, [a], TS, log=log, clock=clock, **loop)
    ctl.set_setpoint("w", 0.03)
    return ctl, daq, events


def periods(loop: ControlLoop, n: int) -> list[dict[str, Any]]:
    """`n` periods of actuator `w`'s outputs, time advanced a period after each."""
    out = []
    for _ in range(n):
        out.append(loop.period()["w"])
        loop.advance(TS)
    return out


class Switchable:
    """A daemon plugin (`broken_daq:Switchable`): the simulated wire in real time (a hardware
    backend, so the daemon latches every fault), whose readings freeze while the file
    `CONTROL_DIR/stale` exists: a test switches the fault on and off from outside."""

    def __init__(self, control_dir: str, **sim: Any) -> None:
        self.sim = SimBackend(realtime=True, **sim)
        self.hardware = True
        self.stale = Path(control_dir) / "stale"
        self.last: Sample | None = None

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        self.sim.open(actuators, sensors)

    def read(self) -> Sample:
        if self.last is not None and self.stale.exists():
            return self.last
        self.last = self.sim.read()
        return self.last

    def command(self, currents: Mapping[str, float]) -> None:
        self.sim.command(currents)

    def advance(self, dt: float) -> None:
        self.sim.advance(dt)

    def close(self) -> None:
        self.sim.close()
