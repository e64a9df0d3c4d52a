"""Latched faults (issue 17, must 2 / hole 14): with `latching`, a fault holds its actuator at zero
current after its cause is gone, until `clear`; `clear` is refused while the cause is present;
after it the controller restarts idle from a known state. Without `latching` (simulated runs)
faults clear themselves as before."""

from __future__ import annotations

import math
from typing import Any

import pytest

from broken_daq import STALE, TS, broken_loop, periods
from smactl.daq.fault import FaultBackend
from smactl.runner import ControlLoop
from smactl.runner.latch import Latch

#: Periods of a frozen DAQ: well past the staleness limit.
FROZEN = 3 * round(STALE / TS)


def _stale_then_fine(**loop: Any) -> tuple[ControlLoop, FaultBackend, list[dict[str, Any]]]:
    """Thirty good periods, a frozen DAQ past the staleness limit, then good readings again."""
    loop_, daq, events = broken_loop(**loop)
    assert periods(loop_, 30)[-1]["fault"] == "none"
    daq.begin("stale")
    periods(loop_, FROZEN)
    daq.end("stale")
    return loop_, daq, events


def test_a_fault_stays_latched_after_its_cause_is_gone() -> None:
    loop, _, events = _stale_then_fine(latching=True)
    after = periods(loop, 50)
    assert all(o["fault"] == "sensor_stale" and o["command_a"] == 0.0 for o in after)
    assert "latched" in loop.state["w"].fault_detail
    assert "smactl clear w" in loop.state["w"].fault_detail
    assert "w" in loop.latches and loop.latches["w"].code == "sensor_stale"
    assert not any(e["code"] == "fault_cleared" for e in events)
    (event,) = [e for e in events if e["code"] == "sensor_stale"]
    assert "latched" in event["message"]


def test_clear_restarts_idle_then_controls_again() -> None:
    loop, _, events = _stale_then_fine(latching=True)
    periods(loop, 5)
    assert loop.clear("w") is None and not loop.latches
    out = periods(loop, 5)
    assert all(o["fault"] == "none" and o["command_a"] == 0.0 for o in out)  # idle
    assert loop.idle("w") and math.isnan(loop.state["w"].setpoint)
    assert events[-1]["code"] == "fault_cleared"
    loop.set_setpoint("w", 0.03)
    assert max(o["command_a"] for o in periods(loop, 20)) > 0.0


def test_clear_is_refused_while_the_cause_is_present() -> None:
    loop, daq, _ = broken_loop(latching=True)
    periods(loop, 30)
    daq.begin("stale")
    periods(loop, FROZEN)
    why = loop.clear("w")
    assert why is not None and "cause is still present: sensor_stale" in why
    assert "w" in loop.latches


def test_clear_without_a_latch_says_so() -> None:
    loop, _, _ = broken_loop(latching=True)
    periods(loop, 3)
    assert loop.clear("w") == "w: nothing latched"


def test_self_clearing_faults_clear_themselves() -> None:
    loop, _, events = _stale_then_fine(latching=True, self_clearing={"sensor_stale"})
    assert periods(loop, 5)[-1]["fault"] == "none"
    assert not loop.latches and any(e["code"] == "fault_cleared" for e in events)


def test_without_latching_faults_clear_themselves_as_before() -> None:
    loop, _, _ = _stale_then_fine()
    assert periods(loop, 5)[-1]["fault"] == "none" and not loop.latches


def test_a_held_failure_latches_and_cannot_be_cleared() -> None:
    loop, _, _ = broken_loop(latching=True)
    periods(loop, 5)
    loop.hold_safe("log_failed", "the log stopped: OSError")
    out = periods(loop, 3)
    assert all(o["fault"] == "log_failed" and o["command_a"] == 0.0 for o in out)
    why = loop.clear("w")
    assert why is not None and "log_failed" in why


def test_restored_latch_holds_from_the_first_period() -> None:
    loop, _, _ = broken_loop(latching=True)
    loop.latch("w", "over_temperature", "before the restart: estimated 131.0 C")
    out = periods(loop, 3)
    assert all(o["fault"] == "over_temperature" and o["command_a"] == 0.0 for o in out)


@pytest.mark.parametrize(
    "bad",
    [[], "x", {"detail": "no code"}, {"code": "", "detail": ""}, {"code": "c", "t": "soon"}],
)
def test_a_latch_from_a_file_is_checked(bad: object) -> None:
    with pytest.raises(ValueError, match="latch"):
        Latch.from_dict(bad)


def test_a_latch_round_trips() -> None:
    a = Latch("sensor_stale", "last reading 0.1 s old", 1.5, 1.7e9)
    assert Latch.from_dict(a.to_dict()) == a


def test_an_actuator_never_driven_does_not_latch() -> None:
    # At start the sensor may not have spoken yet, or the actuator idles: zero current anyway,
    # and a latch would only stand between the operator and the first setpoint.
    loop, daq, _ = broken_loop(latching=True)
    loop.set_setpoint("w", math.nan)  # idle
    periods(loop, 3)
    daq.begin("stale")
    assert periods(loop, FROZEN)[-1]["fault"] == "sensor_stale"
    daq.end("stale")
    assert periods(loop, 3)[-1]["fault"] == "none" and not loop.latches
    loop.set_setpoint("w", 0.03)
    periods(loop, 5)
    daq.begin("stale")
    periods(loop, FROZEN)
    assert loop.latches["w"].code == "sensor_stale"  # driven once: now it latches


def test_after_a_clear_the_current_ramps_up_from_zero() -> None:
    loop, _, _ = _stale_then_fine(latching=True)
    loop.specs[0].clear_ramp_s = 0.2  # 20 periods
    t_est = periods(loop, 5)[-1]["temperature_c"]
    assert loop.clear("w") is None
    out = periods(loop, 5)  # idle: the ramp waits for the first driven period
    assert all(o["command_a"] == 0.0 and o["current_cap_a"] == 0.0 for o in out)
    assert out[0]["reset_c"] == t_est  # restarted from the estimate, as the log says
    assert all("reset_c" not in o for o in out[1:])
    loop.set_setpoint("w", 0.04)  # far away: the controller asks for its most
    out = periods(loop, 30)
    u_max = loop.limits[0].u_max_a
    ramp = out[:19]
    for k, o in enumerate(ramp):
        assert o["current_cap_a"] == pytest.approx(u_max * (k + 1) / 20)
        assert o["command_a"] <= o["current_cap_a"]
    assert ramp[5]["command_a"] == ramp[5]["current_cap_a"]  # it did hold the command down
    assert all("current_cap_a" not in o for o in out[19:])
    assert max(o["command_a"] for o in out[19:]) > ramp[5]["current_cap_a"]
