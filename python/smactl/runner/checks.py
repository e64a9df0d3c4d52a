"""What the loop checks of each reading before a controller may use it (SPEC section 7).

A reading is refused (its actuator to zero current, with a fault code saying why) when it is
missing, stale, from a clock that ran backwards, frozen, non-finite or outside the controller's
valid strain range.

Time you can trust: a reading's age is judged on two clocks, and the larger counts. One is the
backend's own (`t` of the sample against `t` of the reading); the other is the loop's clock
(monotonic in the daemon), against when the loop last saw the reading *change*. A backend that
returns the same sample again, or whose clock stalls, is stale on the loop's clock however
fresh it says it is. A reading whose time goes back is refused (`sensor_clock_backwards`), and
so are readings while the backend's clock runs ahead of the loop's by more than the staleness
limit since it last moved (`sensor_clock_jump`: trajectories and the heater check run on the
backend's time), and
bit-identical values for longer than `frozen_after_s` on a channel whose noise makes repeats
implausible are refused too (`sensor_frozen`; off by default, since quantised channels repeat).

Heater check: where the DAQ measures the wire's voltage and current, a resistance V/I outside the
configured band is refused (`resistance_out_of_band`: an open or shorted wire, a loose lead);
without a configured band, one outside a tenth to ten times the model's is (an implausible
measurement must not reach the thermal estimate). Where it measures the wire's temperature, a
reading above `temperature_measured_max_c` is refused (`over_temperature`); the core cuts on the
estimate (`temperature_limit_c`) always.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

from smactl import _core
from smactl.daq.base import ActuatorSample

#: Most future setpoints a step takes (`smactl._core.CONTROLLER_PREVIEW_MAX`).
PREVIEW_MAX = _core.CONTROLLER_PREVIEW_MAX

#: A refusal: the fault code and its detail.
Refusal = tuple[str, str]

#: Without a configured band, a measured resistance V/I must lie within this factor of the
#: model's, either way: wider than any mismatch of a wire and its model, narrower than a broken
#: measurement (one reading of 2e10 ohm sent the temperature estimate to -1e157 C for good, and
#: with it the over-temperature cut).
PLAUSIBLE_RESISTANCE_FACTOR = 10.0


@dataclass
class ActuatorSpec:
    """What the loop needs to build one actuator's controller."""

    name: str
    model_json: str
    settings_json: str | None = None
    preset: str = "default"
    mode: str = "mpc"
    #: A reading older than this (s, on either clock) is stale; None: the loop's
    #: `stale_after_s`.
    stale_after_s: float | None = None
    #: Bit-identical readings for longer than this (s, loop clock) are a frozen sensor; None:
    #: not checked (a quantised channel repeats legitimately).
    frozen_after_s: float | None = None
    #: The band (ohm) the measured resistance V/I must lie in while it is measured (an open or
    #: shorted wire, a loose lead); None: not checked.
    resistance_band_ohm: tuple[float, float] | None = None
    #: A driven wire whose strain does not follow the offline model's expected change for this
    #: long (s) is not responding (`verify.ResponseCheck`); None: not checked.
    response_timeout_s: float | None = None
    #: The smallest expected strain change that is judged.
    response_min_strain: float = 0.003
    #: A measured wire temperature (where the DAQ measures one) above this (C) is refused
    #: (`over_temperature`); None: the controller's estimate limit.
    temperature_measured_max_c: float | None = None
    #: After a cleared fault the command's cap ramps from 0 to `u_max_a` over this long (s) from
    #: the first driven period; 0: no ramp.
    clear_ramp_s: float = 0.0


@dataclass
class ActuatorState:
    """Per-actuator bookkeeping the loop keeps between periods."""

    name: str
    setpoint: float = math.nan
    #: The setpoints of the next periods (the MPC's reference over its horizon), if known.
    preview: tuple[float, ...] = ()
    open_loop_a: float = 0.0
    fault: str = "none"
    fault_detail: str = ""
    last_t: float = math.nan
    last: dict[str, Any] = field(default_factory=dict)
    #: Times the adapted model was reset to the offline one (the EKF's divergence or the
    #: lost-model test), and the last one's time (nan: never) and cause.
    model_resets: int = 0
    model_reset_t: float = math.nan
    model_reset_cause: str = ""


@dataclass(frozen=True)
class Limits:
    """What the loop checks itself (from the controller settings in force)."""

    stale_after_s: float
    strain_valid_min: float
    strain_valid_max: float
    temperature_limit_c: float
    #: How many future setpoints the MPC uses (its N2, at most `PREVIEW_MAX`).
    preview_len: int
    frozen_after_s: float | None = None
    #: The band the measured V/I must lie in: the configured one, else the plausible one
    #: around the model's resistance (`PLAUSIBLE_RESISTANCE_FACTOR`).
    resistance_band_ohm: tuple[float, float] = (0.0, math.inf)
    #: Where the band comes from, for the refusal's detail ("": configured).
    resistance_band_note: str = ""
    #: Limit of a measured temperature (C).
    temperature_measured_max_c: float = math.inf
    #: Highest current the controller commands (A), the top of the ramp after a clear.
    u_max_a: float = math.inf
    #: A PWM drive's supply in the model (V; nan for another input): what `supply.sent_duty`
    #: corrects a measured supply to.
    pwm_supply_v: float = math.nan


def limits(spec: ActuatorSpec, default_stale: float) -> Limits:
    """The limits of `spec` (its controller settings; `default_stale` if it names none)."""
    s = json.loads(_core.controller_settings(spec.preset, spec.settings_json))
    stale = spec.stale_after_s if spec.stale_after_s is not None else default_stale
    band, note = spec.resistance_band_ohm, ""
    thermal = _core.Model.from_json(spec.model_json).thermal
    if band is None:
        r = thermal.resistance_ohm
        k = PLAUSIBLE_RESISTANCE_FACTOR
        band = (r / k, r * k)
        note = f"; unset: {1 / k:g} to {k:g} times the model's {r:g} ohm"
    measured = spec.temperature_measured_max_c
    return Limits(
        stale,
        s["strain_valid_min"],
        s["strain_valid_max"],
        s["temperature_limit_c"],
        min(int(s["mpc"]["n2"]), PREVIEW_MAX),
        spec.frozen_after_s,
        band,
        note,
        s["temperature_limit_c"] if measured is None else measured,
        s["u_max_a"],
        thermal.supply_v if thermal.input == "pwm" else math.nan,
    )


def _raw(a: ActuatorSample) -> tuple[float, float, float]:
    """The measured values of a reading (what a frozen sensor repeats)."""
    return (a.strain, a.current_a, a.voltage_v)


@dataclass
class Freshness:
    """One actuator's readings as the loop saw them arrive, on the loop's clock."""

    #: Backend time of the latest reading seen.
    t: float = math.nan
    #: Loop clock when a reading with a later `t` last arrived.
    arrived: float = math.nan
    #: Loop clock since which the measured values have not changed, and those values.
    same_since: float = math.nan
    raw: tuple[float, float, float] | None = None
    #: The sample's (backend) time when it last moved, and the loop clock then.
    sample_t: float = math.nan
    sample_at: float = math.nan

    def see(self, a: ActuatorSample, t_now: float, now: float, limit: float) -> Refusal | None:
        """Takes in this period's reading (the sample's time `t_now`, the loop's clock `now`);
        a refusal if its time went back, or if the backend's clock ran ahead of the loop's by
        more than `limit` since it last moved."""
        jump = self._sample(t_now, now)
        if math.isfinite(self.t) and a.t < self.t:
            back = self.t - a.t
            self.t = a.t  # re-based: readings moving on from here are new again
            return "sensor_clock_backwards", f"reading time went back {back:.6g} s"
        if not a.t == self.t:  # a new reading (or the first)
            self.t, self.arrived = a.t, now
            raw = _raw(a)
            if raw != self.raw:
                self.raw, self.same_since = raw, now
        if jump > limit:
            return "sensor_clock_jump", (
                f"the backend's clock jumped {jump:.6g} s ahead of the loop's (limit {limit:g} s)"
            )
        return None

    def _sample(self, t_now: float, now: float) -> float:
        """How far the backend's clock ran ahead of the loop's since it last moved (0 when it
        did not move; re-based whenever it does)."""
        if t_now == self.sample_t:
            return 0.0
        ahead = (t_now - self.sample_t) - (now - self.sample_at)
        self.sample_t, self.sample_at = t_now, now
        return ahead if math.isfinite(ahead) else 0.0

    def age(self, now: float) -> float:
        """Loop-clock time since a new reading last arrived (inf before the first)."""
        return now - self.arrived if math.isfinite(self.arrived) else math.inf

    def frozen_for(self, now: float) -> float:
        """Loop-clock time the measured values have stayed bit-identical."""
        return now - self.same_since if math.isfinite(self.same_since) else 0.0


def check_reading(
    a: ActuatorSample | None,
    t_now: float,
    now: float,
    seen: Freshness,
    lim: Limits,
) -> Refusal | None:
    """Why reading `a` cannot be used (fault code, detail), or None. `t_now`: the sample's
    time (backend clock); `now`: the loop's clock; `seen`: this actuator's history."""
    if a is None or not math.isfinite(a.t):
        return "sensor_missing", "no reading from the DAQ"
    # The loop's clock and the backend's may disagree by as much as a reading may be old.
    clock = seen.see(a, t_now, now, lim.stale_after_s)
    # Old on the backend's own clock first: a reading older than allowed is stale even when it
    # is also older than the one before.
    age = t_now - a.t
    if clock is None and age <= lim.stale_after_s:
        age = max(age, seen.age(now))
    if not age <= lim.stale_after_s:
        return "sensor_stale", f"last reading {age:.3f} s old (limit {lim.stale_after_s:g} s)"
    if clock is not None:
        return clock
    hot = a.temperature_measured_c
    if hot > lim.temperature_measured_max_c:  # nan (not measured) compares false
        return "over_temperature", (
            f"measured temperature {hot:.1f} C, limit {lim.temperature_measured_max_c:g} C"
        )
    if not math.isfinite(a.strain):
        return "sensor_non_finite", f"strain reads {a.strain}"
    if not lim.strain_valid_min <= a.strain <= lim.strain_valid_max:
        return "sensor_out_of_range", (
            f"strain {a.strain:g} outside the valid range "
            f"[{lim.strain_valid_min:g}, {lim.strain_valid_max:g}]"
        )
    band = _resistance_refusal(a.resistance_ohm, lim)
    if band is not None:
        return band
    frozen = seen.frozen_for(now)
    if lim.frozen_after_s is not None and frozen > lim.frozen_after_s:
        return "sensor_frozen", (
            f"readings bit-identical for {frozen:.3f} s (limit {lim.frozen_after_s:g} s)"
        )
    return None


def _resistance_refusal(r: float, lim: Limits) -> Refusal | None:
    """A measured resistance outside its band (not measured, nan: nothing to judge)."""
    low, high = lim.resistance_band_ohm
    if math.isnan(r) or low <= r <= high:
        return None
    return "resistance_out_of_band", (
        f"measured resistance {r:.4g} ohm outside [{low:g}, {high:g}] ohm"
        f"{lim.resistance_band_note} (an open or shorted wire, a loose lead?)"
    )
