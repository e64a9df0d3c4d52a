"""Heater checks (issue 17, must 3 in part): a measured resistance V/I outside its configured
band (an open or shorted wire, a loose lead) puts the actuator in its safe state, and in the
daemon latches like any fault."""

from __future__ import annotations

import math
from typing import Any

import pytest

from broken_daq import TS, broken_loop, periods
from smactl.config.load import validate_config
from smactl.runner import ControlLoop


def _resistance(loop_out: dict) -> float:
    return float(loop_out["resistance_ohm"])


@pytest.mark.parametrize("ohm", [50.0, 0.1])  # an open-ish wire, a shorted one
def test_a_resistance_out_of_its_band_is_refused_and_latches(ohm: float) -> None:
    # Latching as in the daemon: at zero current V/I is not measured any more, so without the
    # latch the wire would be driven again the next period (as `smactl sim` would: flapping).
    loop, daq, events = broken_loop({"resistance_band_ohm": (0.5, 10.0)}, latching=True)
    good = periods(loop, 30)[-1]
    r = _resistance(good)
    assert good["fault"] == "none" and 0.5 <= r <= 10.0
    daq.volts_scale = ohm / r
    out = periods(loop, 10)
    assert out[0]["fault"] == "resistance_out_of_band" and out[0]["command_a"] == 0.0
    assert all(o["fault"] == "resistance_out_of_band" and o["command_a"] == 0.0 for o in out)
    (e,) = [e for e in events if e["code"] == "resistance_out_of_band"]
    assert "outside [0.5, 10] ohm" in e["message"] and "open or shorted" in e["message"]


def test_without_a_band_nothing_is_checked() -> None:
    loop, daq, _ = broken_loop()
    periods(loop, 30)
    daq.volts_scale = 3.0
    assert all(o["fault"] != "resistance_out_of_band" for o in periods(loop, 5))


def test_an_unmeasured_resistance_is_not_judged() -> None:
    # No current, no V/I: an idle wire's resistance is nan, not out of band.
    loop, _, _ = broken_loop({"resistance_band_ohm": (0.5, 10.0)})
    loop.set_setpoint("w", math.nan)
    out = periods(loop, 5)
    assert all(o["fault"] == "none" and math.isnan(_resistance(o)) for o in out)


def test_the_band_is_configured_and_checked() -> None:
    base = {"name": "w", "resistance_min_ohm": 1.0, "resistance_max_ohm": 4.0}
    cfg = validate_config({"actuator": [base]})
    assert cfg.actuator[0].resistance_band() == (1.0, 4.0)
    one = validate_config({"actuator": [{"name": "w", "resistance_max_ohm": 4.0}]})
    assert one.actuator[0].resistance_band() == (0.0, 4.0)
    assert validate_config({"actuator": [{"name": "w"}]}).actuator[0].resistance_band() is None
    with pytest.raises(ValueError, match="resistance_max_ohm"):
        validate_config({"actuator": [{**base, "resistance_max_ohm": 0.5}]})


def _steps(loop: ControlLoop, levels: list[float], each: int) -> list[dict[str, Any]]:
    """`each` periods at each setpoint of `levels`."""
    out = []
    for level in levels:
        loop.set_setpoint("w", level)
        out += periods(loop, each)
    return out


#: The simulated wire lags the package's model by up to about 2.5 s after a step (its thermal
#: time constant is not the model's): a timeout of a few time constants, as docs/daemon.md says.
TIMEOUT_S = 3.0


def test_a_responding_wire_passes_the_heater_check() -> None:
    # Steps up and down for 23 s with the check on: the model's expectation is met throughout.
    loop, _, events = broken_loop({"response_timeout_s": TIMEOUT_S}, latching=True)
    out = _steps(loop, [0.01, 0.035, 0.015, 0.04, 0.02, 0.03, 0.01, 0.035], 300)
    assert all(o["fault"] == "none" for o in out), {o["fault"] for o in out}
    assert not any(e["code"] == "no_response" for e in events)


def test_an_open_heater_is_no_response_and_latches() -> None:
    loop, daq, events = broken_loop({"response_timeout_s": TIMEOUT_S}, latching=True)
    _steps(loop, [0.01], 200)
    daq.open_heater = True  # commands taken, no current flows: the wire stays put
    out = _steps(loop, [0.035], 600)
    faulted = [i for i, o in enumerate(out) if o["fault"] == "no_response"]
    assert faulted, "the open heater was never noticed"
    first = faulted[0]
    assert first * TS <= TIMEOUT_S  # the timeout counts from when the model expects a change
    assert all(o["fault"] == "no_response" and o["command_a"] == 0.0 for o in out[first + 1 :])
    (e,) = [e for e in events if e["code"] == "no_response"]
    assert "expects a strain change" in e["message"] and "open heater" in e["message"]
    daq.open_heater = False
    assert loop.clear("w") is None  # a person fixed it: the check starts afresh
    assert all(o["fault"] == "none" for o in _steps(loop, [0.03, 0.015], 300))


def test_the_heater_check_is_off_unless_asked_for() -> None:
    loop, daq, _ = broken_loop(latching=True)
    _steps(loop, [0.01], 100)
    daq.open_heater = True
    assert all(o["fault"] == "none" for o in _steps(loop, [0.035], 300))


def test_a_measured_temperature_over_its_limit_is_the_safe_state_until_it_cools() -> None:
    loop, daq, events = broken_loop({"temperature_measured_max_c": 90.0}, latching=True)
    daq.measured_c = 70.0
    assert periods(loop, 30)[-1]["fault"] == "none"
    daq.measured_c = 95.0  # the wire is hotter than the estimate says
    out = periods(loop, 5)
    assert all(o["fault"] == "over_temperature" and o["command_a"] == 0.0 for o in out)
    assert out[0]["temperature_measured_c"] == 95.0
    (e,) = [e for e in events if e["code"] == "over_temperature"]
    assert "measured temperature 95.0 C, limit 90 C" in e["message"]
    why = loop.clear("w")
    assert why is not None and "still present: over_temperature" in why
    daq.measured_c = math.nan  # a thermometer that stops reading does not hold the wire
    periods(loop, 2)
    assert loop.clear("w") is None


def test_without_a_measured_limit_the_estimate_limit_applies_to_the_measurement() -> None:
    loop, daq, _ = broken_loop()
    daq.measured_c = loop.limits[0].temperature_limit_c + 1.0
    assert periods(loop, 3)[-1]["fault"] == "over_temperature"
