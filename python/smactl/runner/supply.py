"""A PWM driver's measured supply (`ActuatorSample.supply_v`): each duty the controller plans
on the model's supply `Vs` is sent as the duty that delivers the same power on the supply
measured this period, `D (Vs / Vs(k))^2` (`sent_duty`), so a supply that sags under load or
drifts does not change the power the wire gets. Bounded: the correction at most doubles a duty
(a supply down to 71 % of `Vs`; a lower reading, a failing supply or a wrong sensor, is not
trusted further) and at least quarters it, and the duty sent never exceeds `u_max`."""

from __future__ import annotations

import math

#: The correction's bounds, `(Vs / Vs(k))^2`.
FACTOR_MIN, FACTOR_MAX = 0.25, 2.0
#: A reading outside (0, SUPPLY_MAX_V] is not a supply voltage: no correction.
SUPPLY_MAX_V = 100.0


def sent_duty(duty: float, measured_v: float, nominal_v: float, u_max: float) -> float | None:
    """The duty to send for the planned `duty` (see the module doc), or None when nothing is
    corrected (not a PWM drive: `nominal_v` nan; no usable reading; a zero duty)."""
    if not (math.isfinite(nominal_v) and nominal_v > 0 and math.isfinite(duty) and duty > 0):
        return None
    if not (math.isfinite(measured_v) and 0.0 < measured_v <= SUPPLY_MAX_V):
        return None
    ratio = nominal_v / measured_v
    factor = min(FACTOR_MAX, max(FACTOR_MIN, ratio * ratio))  # `**` raises on overflow
    return min(duty * factor, u_max)
