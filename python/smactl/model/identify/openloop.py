"""Predicting with a model in open loop, as the controller predicts: the latent-heat check's
score (`check_rows`, `check_rms`, which `fit` chooses the latent heat by), the NPM alone along
temperatures (`npm_predict`), and a validation run on a simulated wire at random currents
(`random_currents`, `open_loop_run`, thesis Fig. 2.12)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from smactl import _core, analysis
from smactl.daq.base import DaqBackend
from smactl.model.identify.data import IdentificationData

#: These controllers predict, they drive nothing: their thermal cut is lifted, so their estimate
#: always follows the current that flowed (a cut would zero their own command).
_NO_CUT = '{"temperature_limit_c": 1e6, "temperature_resume_c": 9e5}'

#: Controller settings the check is predicted with (`check_rms`): the default ones, the
#: strain-driven temperature correction and convection multiplier included, as in operation
#: (a purely open-loop prediction chose 8 J/g on `flexinol_90c`, where closed loop is best near
#: 16-24; this one chooses 16.1, and 0 on a wire without latent heat), but the temperature
#: correction at 0.02 per sample (up to 0.5 K) instead of the controller's 0.2 (2 K): the check
#: judges the thermal model, and the stronger correction hides much of a wrong latent heat (on
#: a wire without any, the best wrong candidate's check RMS 1.17 x the right one's, not 1.7 x).
CHECK_SETTINGS = _core.controller_settings(
    "default", '{"temperature_gain": 0.02, "temperature_step_max_c": 0.5, ' + _NO_CUT[1:]
)

#: Controller settings of `open_loop_run`: the thermal model (with latent heat) and the
#: offline NPM only, no correction from the measured strain.
OPEN_LOOP_SETTINGS = _core.controller_settings(
    "default", '{"temperature_gain": 0.0, "adapt": false, "bias_gain": 0.0, ' + _NO_CUT[1:]
)


def check_rows(data: IdentificationData) -> tuple[int, int] | None:
    """`(first sample, samples)` of the latent-heat check (None without one)."""
    for m in data.markers:
        if m.phase == "check":
            return (m.k, m.samples) if m.k > 0 and m.k + m.samples <= len(data.t) else None
    return None


def check_rms(
    model: _core.Model, data: IdentificationData, rows: tuple[int, int], t0: float
) -> float:
    """RMS error of the offline NPM's prediction of the check (`rows`, see `check_rows`) by a
    controller with `CHECK_SETTINGS` in open loop, against the measured strain, from `t0`, the
    temperature the fit had just before it (the hot rest: fully austenite, on the major loop)."""
    k0, n = rows
    ctl = _core.Controller(model.to_json(), CHECK_SETTINGS)
    ctl.mode = "open-loop"
    ctl.reset(t0)
    pred = np.empty(n)
    for i, k in enumerate(range(k0, k0 + n)):
        u = float(data.applied_a[k + 1]) if k + 1 < len(data.t) else 0.0
        out = ctl.step(float(data.strain[k]), math.nan, float(data.resistance_ohm[k]), True, u)
        pred[i] = out["strain_pred_offline"]
    return analysis.rms_error(pred, data.strain[k0 : k0 + n])


def npm_predict(
    model: _core.Model, temperature_c: Sequence[float] | np.ndarray, t0: float | None = None
) -> np.ndarray:
    """Open-loop NPM prediction along a temperature sequence, from the major loop at `t0`
    (default: the ambient temperature, where the controller starts)."""
    temps = np.asarray(temperature_c, dtype=float)
    npm = model.npm(model.thermal.ambient_c if t0 is None else t0)
    return np.asarray(npm.run(temps.tolist()), dtype=float)


def random_currents(
    duration_s: float,
    ts: float,
    i_min_a: float,
    i_max_a: float,
    rates_a_per_s: Sequence[float] = (0.005, 0.010, 0.020),
    seed: int = 1,
    max_hold_s: float = 3.0,
) -> np.ndarray:
    """The thesis's validation input (Fig. 2.12): ramps between random currents in
    `[i_min, i_max]`, an equal share of the time at each rate, random holds up to `max_hold_s`
    at each target. One current per period, starting at `i_min`."""
    rng = np.random.default_rng(seed)
    knots_t, knots_u = [0.0], [i_min_a]
    t, each = 0.0, duration_s / len(rates_a_per_s)
    for j, rate in enumerate(rates_a_per_s):
        while t < (j + 1) * each:
            target = float(rng.uniform(i_min_a, i_max_a))
            t += abs(target - knots_u[-1]) / rate
            knots_t.append(t)
            knots_u.append(target)
            t += float(rng.uniform(0.0, max_hold_s))
            knots_t.append(t)
            knots_u.append(target)
    n = round(duration_s / ts)
    return cast(np.ndarray, np.interp(np.arange(n) * ts, knots_t, knots_u))


@dataclass
class OpenLoopRun:
    """A run at given currents: the estimated temperature, the NPM prediction and the truth."""

    current_a: np.ndarray
    temperature_c: np.ndarray
    strain: np.ndarray
    strain_true: np.ndarray
    strain_pred: np.ndarray

    def rms(self, start: int = 0) -> float:
        """RMS of prediction minus true strain from sample `start` on."""
        e = self.strain_pred[start:] - self.strain_true[start:]
        return float(np.sqrt(np.mean(e[np.isfinite(e)] ** 2)))


def open_loop_run(
    model: _core.Model,
    daq: DaqBackend,
    actuator: str,
    currents: Sequence[float] | np.ndarray,
    ts: float,
) -> OpenLoopRun:
    """Drives a simulated backend with `currents` (one per period) and predicts the strain with
    the model's NPM on the controller's temperature estimate: a controller in open loop, its
    strain-driven corrections off (`OPEN_LOOP_SETTINGS`), so the latent heat comes from the
    model's strain as in closed loop."""
    n = len(currents)
    u = np.asarray(currents, dtype=float)
    ctl = _core.Controller(model.to_json(), OPEN_LOOP_SETTINGS)
    ctl.mode = "open-loop"
    r, y, y_true, temps, pred = (np.full(n, math.nan) for _ in range(5))
    for k in range(n):
        a = daq.read().actuators[actuator]
        r[k], y[k], y_true[k] = a.resistance_ohm, a.strain, a.strain_true
        out = ctl.step(a.strain, math.nan, a.resistance_ohm, True, float(u[k]))
        temps[k], pred[k] = out["temperature_c"], out["strain_pred_offline"]
        daq.command({actuator: float(u[k])})
        daq.advance(ts)
    return OpenLoopRun(u, temps, y, y_true, pred)
