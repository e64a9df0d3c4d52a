"""Cutting a run into its FOR curves (`extract_curves`), on the temperatures the fit uses
(`fit_temperatures`), and the direction the wire moves in (`wire_direction`,
`monotone_strain`).

**Which samples are a curve.** The estimated temperature lags the current (thermal time
constant about 6 s: at 5 mA/s it runs 10-15 K behind the steady state), so it keeps moving for
a moment after the current reverses. A curve starts at the estimated temperature's turning point
inside the ramp back (its extremum there) and ends with the closing hold, during which the
temperature finishes its travel along the curve; its level (T_mem of (2.20)) is the temperature
at the turning point. The closing hold also returns the wire to the rest state the next curve
starts from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from smactl import _core
from smactl.model.identify.data import IdentificationData, Marker
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.thermal import estimate_temperatures


@dataclass
class CurveData:
    """The samples of one FOR curve: from the temperature's turning point to the end of the
    closing hold."""

    kind: str
    index: int
    level_a: float
    k_start: int
    k_end: int
    temperature_c: np.ndarray
    strain: np.ndarray

    @property
    def level_c(self) -> float:
        """The curve's starting temperature (its level)."""
        return float(self.temperature_c[0])


def fit_temperatures(
    data: IdentificationData, thermal: _core.ThermalParams | None = None
) -> np.ndarray:
    """The temperatures the curves are cut and fitted on: the recorded (heat-only) estimate,
    recomputed with `thermal` when given and different, and with the latent heat taken from
    the measured strain when the thermal model has one (`estimate_temperatures`)."""
    th = data.thermal if thermal is None else thermal
    args = (th, data.settings.ts, data.applied_a, data.resistance_ohm)
    if th.latent_heat_j_per_g > 0.0:
        return estimate_temperatures(*args, data.strain)
    if thermal is not None and thermal.to_json() != data.thermal.to_json():
        return estimate_temperatures(*args)
    return data.temperature_c


def extract_curves(
    data: IdentificationData, temperature_c: np.ndarray | None = None
) -> list[CurveData]:
    """Cuts the run into its curves (see the module doc) on `temperature_c`, by default the
    temperatures `fit` uses (`fit_temperatures`)."""
    temps = fit_temperatures(data) if temperature_c is None else temperature_c
    spans: dict[tuple[str, int], dict[str, Marker]] = {}
    for m in data.markers:
        if m.curve in ("fod", "foa"):
            spans.setdefault((m.curve, m.index), {})[m.phase] = m
    curves = []
    for (kind, index), ph in sorted(spans.items(), key=lambda kv: (kv[0][0] != "fod", kv[0][1])):
        missing = [p for p in ("reverse", "tail") if p not in ph]
        if missing:
            raise IdentifyError(f"{kind.upper()} curve {index}: phases {missing} not recorded")
        lo = ph["reverse"].k
        hi = ph["tail"].k + ph["tail"].samples
        if not 0 <= lo < hi <= len(temps):
            raise IdentifyError(f"{kind.upper()} curve {index}: samples {lo}..{hi} not recorded")
        rev = ph["reverse"].k
        seg = temps[rev : rev + ph["reverse"].samples]
        ok = np.isfinite(seg)
        if not ok.any():
            raise IdentifyError(f"{kind.upper()} curve {index}: no finite temperature")
        masked = np.where(ok, seg, -np.inf if kind == "fod" else np.inf)
        k0 = rev + int(np.argmax(masked) if kind == "fod" else np.argmin(masked))
        t, y = temps[k0:hi], data.strain[k0:hi]
        keep = np.isfinite(t) & np.isfinite(y)
        curves.append(
            CurveData(kind, index, ph["reverse"].level_a, k0, hi, t[keep].copy(), y[keep].copy())
        )
    return curves


class Curve(Protocol):
    """What `wire_direction` reads of a curve or a branch."""

    temperature_c: np.ndarray
    strain: np.ndarray


def wire_direction(curves: Sequence[Curve]) -> float:
    """-1 if the wire's strain falls as it heats (a wire that contracts, every SMA actuator
    under a bias load), +1 if it rises: the sign of the strain's change along the temperature's
    direction over all curves together, each curve end to end, weighted by how far it moved
    (the curves that only expand with the temperature, below or above the transformation, must
    not outvote the ones that transform: on a 0.1 mm wire they did, and every curve was
    flattened)."""
    moved = sum(
        float((c.strain[-1] - c.strain[0]) * np.sign(c.temperature_c[-1] - c.temperature_c[0]))
        for c in curves
        if len(c.strain) >= 2
    )
    return -1.0 if moved <= 0 else 1.0


def monotone_strain(c: CurveData, direction: float) -> np.ndarray:
    """The curve's strain made monotone in the wire's direction (isotonic regression in sample
    order, scipy's pool-adjacent-violators), which is what the network is trained on.

    Why: a first-order curve starts where the current reverses, but the wire's temperature
    lags the thermal model's estimate (latent heat, the model's own error), so the wire keeps
    transforming for a moment while the estimate already runs back: the recorded strain dips
    against the hysteresis's direction at the curve's start. A network fitted to the dip bends
    the model the wrong way there, and the MPC, predicting that cooling first lowers the
    strain, can hold the wire in the dead band (measured on flexinol_90c_thin: sine RMS 0.012
    against 0.0008 once the curves are monotone, docs/identification.md)."""
    from scipy.optimize import isotonic_regression  # the `identify` extra

    falling_t = c.temperature_c[-1] < c.temperature_c[0]
    increasing = (direction < 0) == falling_t
    return np.asarray(isotonic_regression(c.strain, increasing=increasing).x, dtype=float)
