"""Time you can trust (issue 17): the loop judges a reading's age on its own clock as well as the
backend's, refuses a clock that runs backwards and a frozen sensor, times `read()` and
`command()`, and is honest about a failed `command()`.

The backends here are the real simulated wire (`SimBackend`) behind a thin wrapper that breaks
one thing the way a real DAQ does; the loop's clock is a counter the test moves, so every
assertion is in periods, not wall time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from smactl.daq.base import Sample
from smactl.daq.sim import SimBackend
from smactl.loop.daemon.stats import LoopStats
from smactl.runner import ActuatorSpec, ControlLoop

TS = 0.01
STALE = 3 * TS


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
    `fail_command` makes `command()` raise (`fail_zero`: a zero command too)."""

    hardware = True

    def __init__(self, clock: Clock) -> None:
        self.sim = SimBackend()
        self.clock = clock
        self.repeat = self.frozen = self.fail_command = self.fail_zero = False
        self.back_s = self.slow_s = 0.0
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
        self.sim.command(currents)

    def advance(self, dt: float) -> None:
        self.sim.advance(dt)
        self.clock.now += dt

    def close(self) -> None:
        self.sim.close()


@pytest.fixture(scope="module")
def model_json() -> str:
    path = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"
    return path.read_text()


def _loop(model_json: str, **spec: Any) -> tuple[ControlLoop, Broken, list[dict[str, Any]]]:
    clock = Clock()
    daq = Broken(clock)
    daq.open(["w"])
    events: list[dict[str, Any]] = []
    states: list[dict[str, Any]] = []

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        if topic == "/events":
            events.append(dict(msg))
        elif topic.endswith("/state"):
            states.append(dict(msg))

    a = ActuatorSpec("w", model_json, None, "default", "mpc", STALE, **spec)
    loop = ControlLoop(daq, [a], TS, log=log, clock=clock)
    loop.set_setpoint("w", 0.03)
    loop.states = states  # type: ignore[attr-defined]
    return loop, daq, events


def _periods(loop: ControlLoop, n: int) -> list[dict[str, Any]]:
    out = []
    for _ in range(n):
        out.append(loop.period()["w"])
        loop.advance(TS)
    return out


def test_a_repeated_sample_is_stale_on_the_loops_clock(model_json: str) -> None:
    # The hole: a backend returning its last sample again had age 0 for ever and the MPC wound
    # the current up towards its limit (0.48 A in 100 of 100 periods).
    loop, daq, events = _loop(model_json)
    assert _periods(loop, 50)[-1]["fault"] == "none"
    daq.repeat = True
    out = _periods(loop, 100)
    # The first period within the limit may still use it; beyond STALE it is refused.
    faulted = [i for i, o in enumerate(out) if o["fault"] == "sensor_stale"]
    assert faulted and faulted[0] <= round(STALE / TS) + 1
    assert all(o["fault"] == "sensor_stale" for o in out[faulted[0] :])
    assert all(o["command_a"] == 0.0 for o in out[faulted[0] :])
    assert any(e["code"] == "sensor_stale" for e in events)


def test_a_clock_running_backwards_is_refused(model_json: str) -> None:
    loop, daq, events = _loop(model_json)
    _periods(loop, 20)
    daq.back_s = 1.0
    out = _periods(loop, 1)[0]
    assert out["fault"] == "sensor_clock_backwards" and out["command_a"] == 0.0
    assert any(
        e["code"] == "sensor_clock_backwards" and "went back 0.99 s" in e["message"] for e in events
    )


def test_a_frozen_sensor_is_refused_when_asked_for(model_json: str) -> None:
    loop, daq, _ = _loop(model_json, frozen_after_s=0.1)
    _periods(loop, 20)
    daq.frozen = True  # the time moves on, the values do not
    out = _periods(loop, 30)
    faulted = [i for i, o in enumerate(out) if o["fault"] == "sensor_frozen"]
    assert faulted and faulted[0] <= round(0.1 / TS) + 1
    assert all(o["command_a"] == 0.0 for o in out[faulted[0] :])


def test_frozen_is_not_checked_unless_asked_for(model_json: str) -> None:
    loop, daq, _ = _loop(model_json)
    _periods(loop, 20)
    daq.frozen = True
    assert all(o["fault"] == "none" for o in _periods(loop, 30))


def test_a_slow_read_is_an_event_then_a_fault(model_json: str) -> None:
    loop, daq, events = _loop(model_json)
    _periods(loop, 10)
    daq.slow_s = 0.6 * TS  # slow, within the limit
    out = _periods(loop, 5)
    assert [e["code"] for e in events].count("daq_slow") == 1  # one event per slow spell
    assert all(o["fault"] == "none" for o in out)
    daq.slow_s = 0.2  # the hole: a read blocking 200 ms went unnoticed
    out = _periods(loop, 3)
    assert all(o["fault"] == "daq_error" and o["command_a"] == 0.0 for o in out)
    assert any(e["code"] == "daq_error" and "took 0.200 s" in e["message"] for e in events)
    daq.slow_s = 0.0
    assert _periods(loop, 3)[-1]["fault"] == "none"


def test_a_failed_command_is_a_fault_and_zero_goes_out_again(model_json: str) -> None:
    loop, daq, events = _loop(model_json)
    _periods(loop, 30)
    daq.fail_command = True
    out = _periods(loop, 1)[0]
    # The hole: logged "every actuator at zero current" with the fault left at none.
    assert out["fault"] == "daq_error"
    assert daq.commands[-1] == {"w": 0.0}
    (e,) = [e for e in events if e["code"] == "daq_error" and not e["actuator"]]
    assert "command failed" in e["message"] and "zero current commanded again" in e["message"]


def test_a_failed_zero_says_the_driver_may_still_drive(model_json: str) -> None:
    loop, daq, events = _loop(model_json)
    _periods(loop, 30)
    daq.fail_command = daq.fail_zero = True
    assert _periods(loop, 1)[0]["fault"] == "daq_error"
    (e,) = [e for e in events if e["code"] == "daq_error" and not e["actuator"]]
    assert (
        "could not be commanded either" in e["message"] and "may still be driving" in (e["message"])
    )


def test_without_a_clock_the_backends_time_judges_as_before(model_json: str) -> None:
    # Simulated runs (sim, demo, replay) pass no clock: ages on the backend's time only.
    daq = SimBackend()
    daq.open(["w"])
    loop = ControlLoop(daq, [ActuatorSpec("w", model_json)], TS)
    loop.set_setpoint("w", 0.03)
    for _ in range(20):
        assert loop.period()["w"]["fault"] == "none"
        daq.advance(TS)


def test_an_overrun_streak_counts_time_as_well_as_periods() -> None:
    stats = LoopStats()
    for _ in range(3):
        stats.add(0.0, 200e3, True)  # three 200 ms periods
    assert stats.overrun_streak == 3 and stats.overrun_streak_s == pytest.approx(0.6)
    stats.add(0.0, 10.0, False)
    assert stats.overrun_streak == 0 and stats.overrun_streak_s == 0.0
    assert not math.isnan(stats.summary()["step_us"]["max"])
