"""Heater verification (issue 17, must 3), in the spirit of Klipper's `verify_heater`: where the
model expects the wire to respond, it must.

While an actuator is driven, what the offline model expects from the current alone (`HeatOnly`:
nothing taken from the measurements, so a wire that stopped responding cannot drag it along) is
compared with the measured strain from the start of a window. Once the model expects a change
of at least `min_strain` and the measurement has moved less than `RESPONSE_FRACTION` of it (or
the cooling way while the model expects the wire to heat) for longer than `timeout_s`, the wire
is not responding: an open heater, a loose sensor, a driver that does not drive. A measured
response starts a new window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from smactl import _core

#: The share of the expected change the measurement must show to count as a response.
RESPONSE_FRACTION = 0.25
#: ... and of the smallest change judged (`min_strain`), whatever the change expected.
NOISE_FRACTION = 0.6


def heating_direction(model_json: str) -> float:
    """+1 if the model's strain grows as the wire heats, -1 if it shrinks (its major loop,
    from ambient to 150 C above)."""
    model = _core.Model.from_json(model_json)
    ambient = model.thermal.ambient_c
    npm = model.npm(ambient)
    cold = npm.step(ambient)
    return 1.0 if npm.step(ambient + 150.0) > cold else -1.0


class HeatOnly:
    """What the offline model expects of the strain from the current alone: its thermal model
    stepped with the current that flowed (and the model's resistance), its NPM on that
    temperature, nothing taken from the measurements. (The controller's estimate is corrected
    from the measured strain: an open heater's cooling wire dragged it, and the expectation
    with it, until nothing was expected any more.)"""

    def __init__(self, model_json: str, ts: float, t0: float | None = None) -> None:
        model = _core.Model.from_json(model_json)
        self.thermal, self.ts = model.thermal, ts
        self.t = t0 if t0 is not None and math.isfinite(t0) else self.thermal.ambient_c
        self.npm = model.npm(self.t)

    def step(self, applied_a: float) -> float:
        """One period at `applied_a` (A); the strain expected at its end."""
        u = applied_a if math.isfinite(applied_a) else 0.0
        t = self.thermal.step(self.t, u, self.thermal.resistance_ohm, self.ts)
        if math.isfinite(t):
            self.t = t
        return self.npm.step(self.t)


@dataclass
class ResponseCheck:
    """One actuator's window; `expect` every period, `update` every driven period, `reset`
    when it is not driven."""

    timeout_s: float
    min_strain: float
    #: What the model expects from the current alone.
    model: HeatOnly
    #: The sign of the strain's change when the wire heats (the model's major loop).
    heating: float = -1.0
    _pred0: float = math.nan
    _meas0: float = math.nan
    _since: float = math.nan

    def reset(self) -> None:
        """Forget the window (idle, faulted, cleared)."""
        self._pred0 = self._meas0 = self._since = math.nan

    def expect(self, applied_a: float) -> float:
        """The strain the model expects after a period at `applied_a` (call every period)."""
        return self.model.step(applied_a)

    def update(self, t: float, measured: float, predicted: float) -> tuple[str, str] | None:
        """This period's measured and predicted strain at loop time `t`; the refusal
        (`no_response`, detail) once the expected response has been missing too long."""
        if not (math.isfinite(measured) and math.isfinite(predicted)):
            return None
        if not math.isfinite(self._pred0):
            self._pred0, self._meas0 = predicted, measured
            return None
        expected = abs(predicted - self._pred0)
        moved = measured - self._meas0
        seen = abs(moved)
        if expected < self.min_strain:
            return None
        # A wire may lag the model (still moving from the last change), but one that is being
        # heated does not cool: an open heater on a warm wire, whose cooling counted as a
        # response, was never caught while the controller drove it at its limit.
        cooling = moved * self.heating < 0.0 < (predicted - self._pred0) * self.heating
        # A response is a real move: at least 0.6 of the smallest change judged (a quarter of it
        # is the sensor's noise: one noisy sample restarted the window now and then, and the
        # check ran late by the time the model took to expect a change again).
        needed = max(RESPONSE_FRACTION * expected, NOISE_FRACTION * self.min_strain)
        if seen >= needed and not cooling:  # it responds: judge the next change afresh
            self._pred0, self._meas0, self._since = predicted, measured, math.nan
            return None
        if not math.isfinite(self._since):
            self._since = t
        if t - self._since <= self.timeout_s:
            return None
        return "no_response", (
            f"the model expects a strain change of {expected:.4f} and {moved:+.4f} was measured "
            f"in {t - self._since:.2f} s (limit {self.timeout_s:g} s): an open heater, a loose "
            "sensor?"
        )
