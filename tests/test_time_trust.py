"""Time you can trust (issue 17): the loop judges a reading's age on its own clock as well as the
backend's, refuses a clock that runs backwards and a frozen sensor, times `read()` and
`command()`, and is honest about a failed `command()`.

The backends here are the real simulated wire (`SimBackend`) behind a thin wrapper that breaks
one thing the way a real DAQ does; the loop's clock is a counter the test moves, so every
assertion is in periods, not wall time.
"""

from __future__ import annotations

import math

import pytest

from broken_daq import MODEL, STALE, TS, broken_loop, periods
from smactl.daq.sim import SimBackend
from smactl.loop.daemon.stats import LoopStats
from smactl.runner import ActuatorSpec, ControlLoop


def test_a_repeated_sample_is_stale_on_the_loops_clock() -> None:
    # The hole: a backend returning its last sample again had age 0 for ever and the MPC wound
    # the current up towards its limit (0.48 A in 100 of 100 periods).
    loop, daq, events = broken_loop()
    assert periods(loop, 50)[-1]["fault"] == "none"
    daq.begin("stale")
    out = periods(loop, 100)
    # The first period within the limit may still use it; beyond STALE it is refused.
    faulted = [i for i, o in enumerate(out) if o["fault"] == "sensor_stale"]
    assert faulted and faulted[0] <= round(STALE / TS) + 1
    assert all(o["fault"] == "sensor_stale" for o in out[faulted[0] :])
    assert all(o["command_a"] == 0.0 for o in out[faulted[0] :])
    assert any(e["code"] == "sensor_stale" for e in events)


def test_a_clock_running_backwards_is_refused() -> None:
    loop, daq, events = broken_loop()
    periods(loop, 20)
    daq.begin("clock_back", jump_s=1.0)
    out = periods(loop, 1)[0]
    assert out["fault"] == "sensor_clock_backwards" and out["command_a"] == 0.0
    assert any(
        e["code"] == "sensor_clock_backwards" and "went back 0.99 s" in e["message"] for e in events
    )


def test_a_clock_jumping_ahead_is_refused() -> None:
    # The hole: a backend clock stepping 1 s ahead (an NTP step on a wall-clock backend) went
    # unnoticed, and a trajectory (followed on the backend's time) skipped a second at once.
    loop, daq, events = broken_loop()
    periods(loop, 20)
    daq.begin("clock_jump", jump_s=1.0)
    out = periods(loop, 3)
    assert out[0]["fault"] == "sensor_clock_jump" and out[0]["command_a"] == 0.0
    assert [o["fault"] for o in out[1:]] == ["none", "none"]  # consistent again: re-based
    (e,) = [e for e in events if e["code"] == "sensor_clock_jump"]
    assert "the backend's clock jumped 1 s ahead of the loop's (limit 0.03 s)" in e["message"]


def test_a_reading_catching_up_after_a_stall_is_not_a_jump() -> None:
    # The backend's clock is judged from when it last moved: after a stalled sample (its time
    # standing) it moves on as far as the loop's clock did meanwhile. (A reading's own time is
    # not judged: a fresh one after an old one moves on more than the loop's clock did.)
    loop, daq, _ = broken_loop()
    periods(loop, 20)
    daq.begin("stale")
    periods(loop, 10)
    daq.end("stale")
    assert [o["fault"] for o in periods(loop, 3)] == ["none"] * 3


def test_a_clock_running_ahead_within_the_staleness_limit_is_not_a_fault() -> None:
    loop, daq, _ = broken_loop()
    periods(loop, 20)
    daq.begin("clock_jump", jump_s=0.9 * STALE)
    assert all(o["fault"] == "none" for o in periods(loop, 20))


def test_a_frozen_sensor_is_refused_when_asked_for() -> None:
    loop, daq, _ = broken_loop({"frozen_after_s": 0.1})
    periods(loop, 20)
    daq.begin("frozen")  # the time moves on, the values do not
    out = periods(loop, 30)
    faulted = [i for i, o in enumerate(out) if o["fault"] == "sensor_frozen"]
    assert faulted and faulted[0] <= round(0.1 / TS) + 1
    assert all(o["command_a"] == 0.0 for o in out[faulted[0] :])


def test_frozen_is_not_checked_unless_asked_for() -> None:
    loop, daq, _ = broken_loop()
    periods(loop, 20)
    daq.begin("frozen")
    assert all(o["fault"] == "none" for o in periods(loop, 30))


def test_a_slow_read_is_an_event_then_a_fault() -> None:
    loop, daq, events = broken_loop()
    periods(loop, 10)
    daq.begin("slow_read", delay_s=0.6 * TS)  # slow, within the limit
    out = periods(loop, 5)
    assert [e["code"] for e in events].count("daq_slow") == 1  # one event per slow spell
    assert all(o["fault"] == "none" for o in out)
    daq.end("slow_read")
    daq.begin("slow_read", delay_s=0.2)  # the hole: a read blocking 200 ms went unnoticed
    out = periods(loop, 3)
    assert all(o["fault"] == "daq_error" and o["command_a"] == 0.0 for o in out)
    assert any(e["code"] == "daq_error" and "took 0.200 s" in e["message"] for e in events)
    daq.end("slow_read")
    assert periods(loop, 3)[-1]["fault"] == "none"


def test_a_failed_command_is_a_fault_and_zero_goes_out_again() -> None:
    loop, daq, events = broken_loop()
    periods(loop, 30)
    daq.begin("command_error")
    out = periods(loop, 1)[0]
    # The hole: logged "every actuator at zero current" with the fault left at none.
    assert out["fault"] == "daq_error"
    assert abs(daq.inner.read().actuators["w"].current_a) < 3e-3  # the zero went out
    (e,) = [e for e in events if e["code"] == "daq_error" and not e["actuator"]]
    assert "command failed" in e["message"] and "zero current commanded again" in e["message"]


def test_a_failed_zero_says_the_driver_may_still_drive() -> None:
    loop, daq, events = broken_loop()
    periods(loop, 30)
    daq.begin("command_error", fail_zero=True)
    assert periods(loop, 1)[0]["fault"] == "daq_error"
    (e,) = [e for e in events if e["code"] == "daq_error" and not e["actuator"]]
    assert (
        "could not be commanded either" in e["message"] and "may still be driving" in (e["message"])
    )


def test_without_a_clock_the_backends_time_judges_as_before() -> None:
    # Simulated runs (sim, demo, replay) pass no clock: ages on the backend's time only.
    daq = SimBackend()
    daq.open(["w"])
    loop = ControlLoop(daq, [ActuatorSpec("w", MODEL.read_text())], TS)
    loop.set_setpoint("w", 0.03)
    for _ in range(20):
        assert loop.period()["w"]["fault"] == "none"
        daq.advance(TS)


def test_an_overrun_streak_counts_time_as_well_asperiods() -> None:
    stats = LoopStats()
    for _ in range(3):
        stats.add(0.0, 200e3, True)  # three 200 ms periods
    assert stats.overrun_streak == 3 and stats.overrun_streak_s == pytest.approx(0.6)
    stats.add(0.0, 10.0, False)
    assert stats.overrun_streak == 0 and stats.overrun_streak_s == 0.0
    assert not math.isnan(stats.summary()["step_us"]["max"])
