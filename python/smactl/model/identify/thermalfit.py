"""The thermal parameters from a measured temperature (`fit_thermal`), and the check that a
model's temperature estimate can move at all (`estimate_stall`).

**From a measured temperature** (a thermocouple or an IR channel logged beside the input),
h0, h2, the thermal mass and the latent heat of (2.38) are fitted by bounded least squares of
the estimate, stepped as the controller steps it (`estimate_temperatures`, its latent heat taken
from the measured strain), against the measurement. The specific heat stays the prior's (only
the product m c_p is seen); h2 is held at 0 when the records do not span enough temperature to
tell it from h0. The report gives the fit's RMS (K) and its sensitivity: how much the RMS grows
when each parameter moves 10 % off its fit.

**The latent-heat stall.** The controller takes the latent heat from its model's strain
(`ThermalParams.latent_factor`, the fraction transformed per step over the model's cold-to-hot
span). A model whose major loop spans almost nothing, with a latent heat, keeps 1/51 of every
heat-only step: its estimate cannot move, and every prediction is a constant. `estimate_stall`
runs the model as the controller does on a step to the top of its input range and compares the
rise with the heat-only one: fit refuses such a model, the daemon says so when it loads one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from smactl import _core
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.records import Recording
from smactl.model.identify.thermal import estimate_temperatures

#: The share of the heat-only rise below which the estimate is stalled.
STALL_SHARE = 0.5
#: The parameters `fit_thermal` moves, in the order of its vector.
PARAMS = ("h0", "h2", "mass_g", "latent_heat_j_per_g")


def _with(th: _core.ThermalParams, values: dict[str, float]) -> _core.ThermalParams:
    doc = {**json.loads(th.to_json()), **values}
    return _core.ThermalParams.from_json(json.dumps(doc))


def _residuals(
    th: _core.ThermalParams, recs: Sequence[Recording], values: dict[str, float]
) -> np.ndarray:
    cand = _with(th, values)
    out = []
    for r in recs:
        est = estimate_temperatures(cand, r.ts, r.applied, r.resistance_ohm, r.strain)
        ok = np.isfinite(r.temperature_c) & np.isfinite(est)
        out.append(est[ok] - r.temperature_c[ok])
    return np.concatenate(out)


def fit_thermal(
    recordings: Sequence[Recording], prior: _core.ThermalParams
) -> tuple[_core.ThermalParams, dict[str, Any]]:
    """h0, h2, the mass and the latent heat fitted to the records' measured temperature (see
    the module doc); the parameters and the report."""
    recs = [r for r in recordings if r.has_temperature and not r.held_out]
    if not recs:
        raise IdentifyError("no record logs a measured temperature (temperature_measured_c)")
    temps = np.concatenate([r.temperature_c[np.isfinite(r.temperature_c)] for r in recs])
    spread = float(np.ptp(temps))
    if spread < 5.0:
        raise IdentifyError(
            f"the measured temperature moves {spread:.2f} K: too little to fit the thermal model"
        )
    ambient = float(np.median([r.temperature_c[np.isfinite(r.temperature_c)][0] for r in recs]))
    base = _with(prior, {"ambient_c": ambient})
    # h2 only where the records reach far enough above ambient to tell it from h0.
    free = list(PARAMS) if spread > 40.0 else ["h0", "mass_g", "latent_heat_j_per_g"]
    x0 = np.array(
        [max(getattr(base, k), 1e-6 if k != "latent_heat_j_per_g" else 0.0) for k in free]
    )
    scale = np.array([max(abs(v), 1e-3) for v in x0])
    scale[free.index("latent_heat_j_per_g")] = 10.0
    if "h2" in free:
        scale[free.index("h2")] = max(base.h0, 1.0) / 1e4
    lo = np.zeros(len(free))
    lo[free.index("h0")] = 1e-3
    lo[free.index("mass_g")] = x0[free.index("mass_g")] / 100
    hi = np.full(len(free), np.inf)
    hi[free.index("latent_heat_j_per_g")] = 100.0
    x0 = np.clip(x0, lo, np.where(np.isfinite(hi), hi, x0 + 1))

    def f(x: np.ndarray) -> np.ndarray:
        return _residuals(base, recs, dict(zip(free, map(float, x), strict=True)))

    from scipy.optimize import least_squares  # the `identify` extra

    sol = least_squares(f, x0, bounds=(lo, hi), x_scale=scale, method="trf")
    values = dict(zip(free, map(float, sol.x), strict=True))
    fitted = _with(base, values)
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    sens = {}
    for k in free:
        moved = {**values, k: values[k] * 1.1 if values[k] != 0 else scale[free.index(k)] * 0.1}
        sens[f"{k}_x1.1"] = float(np.sqrt(np.mean(_residuals(base, recs, moved) ** 2))) / max(
            rms, 1e-12
        )
    report = {
        "identified": "h0, h2, the thermal mass and the latent heat from the measured "
        "temperature"
        + (
            ""
            if "h2" in free
            else " (h2 held at the prior: the records span too "
            "little temperature to tell it from h0)"
        ),
        "method": "bounded least squares of the estimate (as the controller steps it) against "
        "the measured temperature",
        "records": [r.name for r in recs],
        "ambient_c": ambient,
        "values": {k: getattr(fitted, k) for k in PARAMS},
        "prior": {k: getattr(prior, k) for k in PARAMS},
        "rms_k": rms,
        "sensitivity": sens,
    }
    return fitted, report


def major_span(model: _core.Model) -> float:
    """The strain of the major ascending curve at the lowest FOA level minus the one at the
    highest (the core's `Npm::major_span`)."""
    levels = [c["level_c"] for c in json.loads(model.to_json())["foa"]["curves"]]
    y = model.npm(levels[0]).run([levels[0], levels[-1]])
    return float(y[0] - y[1])


def estimate_stall(model: _core.Model, u_max: float, ts: float = 0.03) -> str | None:
    """Why the model's temperature estimate cannot move (see the module doc), or None. The
    step is `u_max` (in the model's input unit) held for five time constants from ambient."""
    th = model.thermal
    if th.latent_heat_j_per_g <= 0.0 or not (math.isfinite(u_max) and u_max > 0):
        return None
    h = th.h0 + th.h2 * th.ambient_c**2
    tau = th.mass_g * th.cp_j_per_g_k / (h * math.pi * th.diameter_m * th.length_m)
    n = max(10, min(200_000, round(5 * tau / ts)))
    free = th.ambient_c
    for _ in range(n):
        free = th.step(free, u_max, th.resistance_ohm, ts)
    nan = np.full(n, math.nan)
    patch = {"ts": ts, "u_min_a": 0.0, "u_max_a": u_max}
    try:  # a model or limits the core refuses are refused where they are loaded, not here
        settings = _core.controller_settings("default", json.dumps(patch))
        out = _core.predict_record(
            model.to_json(), nan, nan, np.zeros(n, dtype=bool), np.full(n, u_max), 1, settings
        )
    except (ValueError, _core.SmactlError):
        return None
    est = float(np.asarray(out["temperature_c"], dtype=float)[-1])
    rise, free_rise = est - th.ambient_c, free - th.ambient_c
    if not (math.isfinite(rise) and math.isfinite(free_rise)) or free_rise <= 0:
        return None
    if rise >= STALL_SHARE * free_rise:
        return None
    span = major_span(model)
    return (
        f"the temperature estimate stalls: held at {u_max:g} {th.input_unit} for {n * ts:.3g} s "
        f"it rises {rise:.1f} K where heat alone gives {free_rise:.1f} K: the latent heat "
        f"({th.latent_heat_j_per_g:g} J/g) over the model's major-loop span ({span:.3g}) keeps "
        "too little of each step; fit the latent heat (a measured temperature), or set it to 0"
    )
