"""Heater checks (issue 17, must 3 in part): a measured resistance V/I outside its configured
band (an open or shorted wire, a loose lead) puts the actuator in its safe state, and in the
daemon latches like any fault."""

from __future__ import annotations

import math

import pytest

from broken_daq import broken_loop, periods
from smactl.config.load import validate_config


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
