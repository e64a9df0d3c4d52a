"""Heater checks (issue 17, must 3 in part): a measured resistance V/I outside its configured
band (an open or shorted wire, a loose lead) puts the actuator in its safe state, and in the
daemon latches like any fault."""

from __future__ import annotations

import math
from typing import Any

import pytest

from broken_daq import TS, broken_loop, periods
from smactl.config.load import validate_config
from smactl.daq.fault import FaultBackend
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
    daq.begin("resistance", value=ohm / r)
    out = periods(loop, 10)
    assert out[0]["fault"] == "resistance_out_of_band" and out[0]["command_a"] == 0.0
    assert all(o["fault"] == "resistance_out_of_band" and o["command_a"] == 0.0 for o in out)
    (e,) = [e for e in events if e["code"] == "resistance_out_of_band"]
    assert "outside [0.5, 10] ohm" in e["message"] and "open or shorted" in e["message"]


def test_without_a_band_nothing_is_checked() -> None:
    loop, daq, _ = broken_loop()
    periods(loop, 30)
    daq.begin("resistance", value=3.0)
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
#: Judged on the controller's corrected estimate, 3 s passed the steps below on the wire's seed 0
#: only (a false no_response on seeds 1, 4 and 6 of 0-8) and a cold start at 0.5 A false-fired on
#: seeds 2, 3, 5 and 7 even at 8 s; on the current alone (`verify.HeatOnly`) seeds 0-11 pass both.
TIMEOUT_S = 3.0


@pytest.mark.parametrize("seed", [0, 1, 4, 6])
def test_a_responding_wire_passes_the_heater_check(seed: int) -> None:
    # Steps up and down for 23 s with the check on: the model's expectation is met throughout.
    loop, _, events = broken_loop({"response_timeout_s": TIMEOUT_S}, {"seed": seed}, latching=True)
    out = _steps(loop, [0.01, 0.035, 0.015, 0.04, 0.02, 0.03, 0.01, 0.035], 300)
    assert all(o["fault"] == "none" for o in out), {o["fault"] for o in out}
    assert not any(e["code"] == "no_response" for e in events)


def test_an_open_heater_is_no_response_and_latches() -> None:
    loop, daq, events = broken_loop({"response_timeout_s": TIMEOUT_S}, latching=True)
    _steps(loop, [0.01], 200)
    daq.begin("open_heater")  # commands taken, no current flows: the wire stays put
    loop.set_setpoint("w", 0.035)
    out, expected = [], []
    for _ in range(1000):
        out.append(periods(loop, 1)[0])
        expected.append(float(loop.expected[0]))  # what the check's model expects
    faulted = [i for i, o in enumerate(out) if o["fault"] == "no_response"]
    assert faulted, "the open heater was never noticed"
    first = faulted[0]
    # The timeout counts from when the model expects a change (from the current alone; the
    # check's window began at the start, a period's worth of change from here either way).
    expects = next(i for i, e in enumerate(expected) if abs(e - expected[0]) >= 0.003)
    assert first <= expects + round(TIMEOUT_S / TS) + 2, (first, expects)
    assert all(o["fault"] == "no_response" and o["command_a"] == 0.0 for o in out[first + 1 :])
    (e,) = [e for e in events if e["code"] == "no_response"]
    assert "expects a strain change" in e["message"] and "open heater" in e["message"]
    daq.end("open_heater")
    assert loop.clear("w") is None  # a person fixed it: the check starts afresh
    assert all(o["fault"] == "none" for o in _steps(loop, [0.03, 0.015], 300))


def test_an_open_heater_on_a_warm_wire_is_no_response() -> None:
    # The hole: on a warm wire an open heater lets it cool, and the cooling counted as a
    # response while the model expected the wire to contract: with the controller at its limit
    # it went unnoticed for good (20 s seen). A wire being heated does not cool.
    loop, daq, events = broken_loop({"response_timeout_s": TIMEOUT_S}, latching=True)
    assert periods(loop, 1000)[-1]["strain"] < 0.03  # warm: contracted to its 3 %
    daq.begin("open_heater")
    out = _steps(loop, [0.015], 2000)  # told to contract further: the model expects heat
    faulted = [i for i, o in enumerate(out) if o["fault"] == "no_response"]
    assert faulted and faulted[0] * TS <= 2 * TIMEOUT_S, faulted[:1]
    assert out[faulted[0]]["strain"] > 0.04  # it had cooled back
    (e,) = [e for e in events if e["code"] == "no_response"]
    assert "was measured" in e["message"]


def test_the_heater_check_is_off_unless_asked_for() -> None:
    loop, daq, _ = broken_loop(latching=True)
    _steps(loop, [0.01], 100)
    daq.begin("open_heater")
    assert all(o["fault"] == "none" for o in _steps(loop, [0.035], 300))


@pytest.mark.parametrize("band", [None, (0.5, 10.0)])
def test_a_wild_resistance_reading_never_reaches_the_temperature_estimate(
    band: tuple[float, float] | None,
) -> None:
    # The hole: one reading of V/I = 2e10 ohm (a broken voltage channel) was given to the
    # thermal model, band or no band: the estimate went to -1e157 C for good, `clear` was
    # accepted, and the PID drove the wire with the over-temperature cut gone.
    loop, daq, events = broken_loop({"resistance_band_ohm": band}, latching=True)
    loop.set_mode("w", "pid")
    periods(loop, 100)
    daq.begin("resistance", value=1e10)
    out = periods(loop, 3)
    assert all(o["fault"] == "resistance_out_of_band" and o["command_a"] == 0.0 for o in out)
    assert out[0]["resistance_ohm"] is None or math.isnan(out[0]["resistance_ohm"])  # not used
    (e,) = [e for e in events if e["code"] == "resistance_out_of_band"]
    if band is None:  # the plausible band around the model's 2 ohm
        assert "outside [0.2, 20] ohm; unset: 0.1 to 10 times the model's 2 ohm" in e["message"]
    daq.end("resistance")
    periods(loop, 10)
    assert loop.clear("w") is None
    loop.set_setpoint("w", 0.03)
    out = periods(loop, 300)
    assert all(20.0 < o["temperature_c"] < 150.0 for o in out), out[-1]["temperature_c"]
    assert all(o["fault"] == "none" for o in out)


def test_a_wire_at_zero_current_is_never_judged_by_its_noise() -> None:
    # At zero current the simulated wire measures 0.5 mA RMS of noise: V/I of noise over noise
    # (-0.4 ohm, 50 ohm) was taken for a measurement and refused, now and then, idle or not.
    loop, _, events = broken_loop({"resistance_band_ohm": (0.5, 10.0)}, latching=True)
    loop.set_mode("w", "open-loop")
    loop.set_open_loop("w", 0.0)  # driven (a reference), at zero current
    out = periods(loop, 2000)
    assert all(o["fault"] == "none" for o in out), {o["fault"] for o in out}
    assert not any(e["code"] == "resistance_out_of_band" for e in events)


@pytest.mark.parametrize("seed", [0, 8])
def test_a_noisy_loose_sensor_is_caught_on_time(seed: int) -> None:
    # A quarter of the smallest judged change is about the noise of the sim's strain channel
    # (4e-4 RMS): one noisy sample counted as a response, restarted the window and made the
    # check 0.3 s late (seeds 0 and 8 here, and 5 more of 10).
    loop, daq, _ = broken_loop({"response_timeout_s": TIMEOUT_S}, latching=True)
    periods(loop, 1000)
    daq.begin("loose_sensor", noise=4e-4, seed=seed)
    loop.set_setpoint("w", 0.015)
    out, expected = [], []
    for _ in range(1000):
        out.append(periods(loop, 1)[0])
        expected.append(float(loop.expected[0]))
    first = next(i for i, o in enumerate(out) if o["fault"] == "no_response")
    expects = next(i for i, e in enumerate(expected) if abs(e - expected[0]) >= 0.003)
    assert first - expects <= round(TIMEOUT_S / TS) + 10, (first, expects)


def _thermometer(daq: FaultBackend, c: float) -> None:
    """The wire's thermometer reads `c` from now on (nan: it stops reading)."""
    daq.end("over_temperature")
    if math.isfinite(c):
        daq.begin("over_temperature", value=c)


def test_a_measured_temperature_over_its_limit_is_the_safe_state_until_it_cools() -> None:
    loop, daq, events = broken_loop({"temperature_measured_max_c": 90.0}, latching=True)
    _thermometer(daq, 70.0)
    assert periods(loop, 30)[-1]["fault"] == "none"
    _thermometer(daq, 95.0)  # the wire is hotter than the estimate says
    out = periods(loop, 5)
    assert all(o["fault"] == "over_temperature" and o["command_a"] == 0.0 for o in out)
    assert out[0]["temperature_measured_c"] == 95.0
    (e,) = [e for e in events if e["code"] == "over_temperature"]
    assert "measured temperature 95.0 C, limit 90 C" in e["message"]
    why = loop.clear("w")
    assert why is not None and "still present: over_temperature" in why
    _thermometer(daq, math.nan)  # a thermometer that stops reading does not hold the wire
    periods(loop, 2)
    assert loop.clear("w") is None


def test_without_a_measured_limit_the_estimate_limit_applies_to_the_measurement() -> None:
    loop, daq, _ = broken_loop()
    _thermometer(daq, loop.limits[0].temperature_limit_c + 1.0)
    assert periods(loop, 3)[-1]["fault"] == "over_temperature"
