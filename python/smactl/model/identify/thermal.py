"""The wire's thermal model during identification: its parameters (from a wire's geometry, a
simulated plant or JSON), the current range carried over to it, and the temperatures it
estimates over a run (`estimate_temperatures`).

**Temperature.** The thermal model (2.18)/(2.38) with the wire's parameters, exactly as the
controller estimates it (`crates/smactl-core/src/controller.rs`): at sample `k`,
`T(k) = step(T(k-1), u(k-1), R(k))`, `u(k-1)` the current commanded for the last period and
`R(k)` the measured V/I (the model's resistance when V/I is not measured), from the ambient
temperature at zero current. A model identified here therefore predicts on the controller's own
temperature scale (tested bit for bit against `smactl._core.Controller`, without latent heat).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import numpy as np

from smactl import _core
from smactl.daq.base import DaqBackend, DaqError
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.schedule import THESIS_RANGE_A

#: Latent heat of Flexinol's transformation, J/g: Dynalloy's 5.78 cal/g (the datasheet a user of
#: the wire has; Table 2.1 has none).
FLEXINOL_LATENT_HEAT_J_PER_G = 24.18


def thermal_for_wire(
    diameter_m: float, length_m: float, latent_heat_j_per_g: float = FLEXINOL_LATENT_HEAT_J_PER_G
) -> _core.ThermalParams:
    """Table 2.1 scaled to another wire geometry: mass with `d^2 l`, resistance with `l / d^2`,
    and both convection coefficients with `d^(3n-1)`, n = 0.148 (Morgan's correlation for a thin
    horizontal cylinder, the law the simulated plant uses too), with the alloy's latent heat
    (default Flexinol's). The thesis's wire (0.254 mm x 0.1 m) gives Table 2.1 plus the latent
    heat."""
    ref = _core.ThermalParams.thesis()
    if not (math.isfinite(diameter_m) and diameter_m > 0 and math.isfinite(length_m)):
        raise IdentifyError(f"wire geometry d = {diameter_m} m, l = {length_m} m is not usable")
    dr, lr = diameter_m / ref.diameter_m, length_m / ref.length_m
    h = dr ** (3 * 0.148 - 1)
    return _core.ThermalParams(
        mass_g=ref.mass_g * dr * dr * lr,
        cp_j_per_g_k=ref.cp_j_per_g_k,
        length_m=length_m,
        diameter_m=diameter_m,
        ambient_c=ref.ambient_c,
        h0=ref.h0 * h,
        h2=ref.h2 * h,
        resistance_ohm=ref.resistance_ohm * lr / (dr * dr),
        latent_heat_j_per_g=latent_heat_j_per_g,
    )


def with_latent_heat(thermal: _core.ThermalParams, j_per_g: float) -> _core.ThermalParams:
    """`thermal` with another latent heat (J/g, finite and >= 0)."""
    doc = {**json.loads(thermal.to_json()), "latent_heat_j_per_g": j_per_g}
    return thermal_from_json(json.dumps(doc), "latent heat")


def thermal_for_plant(plant: str | PlantConfig) -> _core.ThermalParams:
    """The thermal parameters a user of a simulated wire knows: its geometry (`thermal_for_wire`
    of its diameter and length; `plant` a preset name or a `PlantConfig`). What a datasheet does
    not say (the +10 K batch, the 10 % stronger convection and lower heat capacity of
    `flexinol_90c_thermal10`) stays unknown, as on a real bench. Driven as the plant is (its
    `input` and `supply_v`: then the protocol's range and rate are in that input's unit)."""
    config = PlantConfig.of(plant)
    try:
        p = config.effective_params()
    except DaqError as e:
        raise IdentifyError(str(e)) from e
    thermal = thermal_for_wire(p["diameter_m"], p["length_m"])
    return thermal if config.input in (None, "current") else thermal.with_input(*config.drive())


def thermal_for_backend(daq: DaqBackend, actuator: str) -> _core.ThermalParams:
    """What a user knows of `actuator` on `daq` without being told: a simulated wire's
    geometry (`thermal_for_plant`), else Table 2.1's wire (`thermal_for_wire`), both with
    Flexinol's latent heat (a plugin wire of another make wants `--thermal`)."""
    if isinstance(daq, SimBackend):
        return thermal_for_plant(daq.plant_config(actuator))
    ref = _core.ThermalParams.thesis()
    return thermal_for_wire(ref.diameter_m, ref.length_m)


def current_range(thermal: _core.ThermalParams) -> tuple[float, float]:
    """`THESIS_RANGE_A` carried over to another wire: the currents at which its thermal model
    settles at the temperatures Table 2.1's wire settles at with 150 and 500 mA (36 and 130 C),
    rounded to the mA. Table 2.1's own wire gets (0.15, 0.5); with `thermal_for_wire` the range
    scales as `d^(1 + 1.5 n)` and does not depend on the length."""
    ref = _core.ThermalParams.thesis()
    lo, hi = (
        round(
            thermal.steady_current(ref.steady_state(i, ref.resistance_ohm), thermal.resistance_ohm),
            3,
        )
        for i in THESIS_RANGE_A
    )
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise IdentifyError(
            f"no usable current range from these thermal parameters: [{lo}, {hi}] A"
        )
    return lo, hi


def thermal_from_json(text: str, source: str = "thermal parameters") -> _core.ThermalParams:
    """ThermalParams from JSON (the keys of `ThermalParams.to_json()`; missing ones default to
    Table 2.1)."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise IdentifyError(f"{source}: not JSON: {e}") from e
    if not isinstance(doc, dict):
        raise IdentifyError(f"{source}: expected a JSON object of thermal parameters")
    full = {**json.loads(_core.ThermalParams.thesis().to_json()), **doc}
    try:
        return _core.ThermalParams.from_json(json.dumps(full))
    except (_core.SmactlError, ValueError) as e:
        raise IdentifyError(f"{source}: {e}") from e


def heat_step(thermal: _core.ThermalParams, t: float, u: float, r: float, ts: float) -> float:
    """One period of the heat-only estimate, as the controller steps it: from `t` after `u`
    flowed, with the measured V/I `r`, or the model's resistance where `r` is not finite and
    positive (a backend without V/I). Not finite where the step is not (the caller keeps `t`)."""
    return thermal.step(t, u, r if (math.isfinite(r) and r > 0.0) else thermal.resistance_ohm, ts)


def estimate_temperatures(
    thermal: _core.ThermalParams,
    ts: float,
    applied_a: Sequence[float] | np.ndarray,
    resistance_ohm: Sequence[float] | np.ndarray,
    strain: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """The controller's temperature estimate over a run: `T(k) = step(T(k-1), u(k-1), R(k))`
    from the ambient temperature, with `applied_a[k] = u(k-1)` and `R(k)` the measured V/I
    (non-finite or non-positive: the model's resistance).

    With `strain` (the measured strain per sample) and a thermal model with latent heat, each
    step keeps `latent_factor(dT, dy, span)` of its heat-only change, `dy` the step's change of
    the strain smoothed over `LATENT_SMOOTHING_S` (zero phase: the run is recorded) and `span`
    its cold-to-hot range (`strain_span`): the same latent heat the controller takes from its
    model's strain, here from the wire's, since there is no model yet."""
    latent = strain is not None and thermal.latent_heat_j_per_g > 0.0
    y = _smoothed(np.asarray(strain, dtype=float), ts) if latent else None
    span = strain_span(y, applied_a) if y is not None else 0.0
    t = thermal.ambient_c
    out = np.empty(len(applied_a))
    for k, (u, r) in enumerate(zip(applied_a, resistance_ohm, strict=True)):
        t_next = heat_step(thermal, t, float(u), float(r), ts)
        if y is not None and k > 0 and span != 0.0:
            dy = y[k] - y[k - 1]
            if math.isfinite(dy):
                t_next = t + (t_next - t) * thermal.latent_factor(t_next - t, dy, span)
        if math.isfinite(t_next):
            t = t_next
        out[k] = t
    return out


#: Window of the zero-phase moving average on the measured strain before its changes give the
#: latent heat (`estimate_temperatures`), s: 1 s takes the camera noise (4e-4 per sample)
#: down about 6 times; the identification ramps (5 mA/s) change the strain over tens of seconds.
LATENT_SMOOTHING_S = 1.0


def _smoothed(y: np.ndarray, ts: float) -> np.ndarray:
    """Zero-phase moving average of `y` over `LATENT_SMOOTHING_S`, gaps filled in time."""
    from scipy.ndimage import uniform_filter1d  # the `identify` extra

    ok = np.isfinite(y)
    if not ok.any():
        return y
    idx = np.arange(len(y))
    filled = np.interp(idx, idx[ok], y[ok])
    n = max(1, round(LATENT_SMOOTHING_S / ts))
    return uniform_filter1d(filled, size=n, mode="nearest")


def strain_span(strain: np.ndarray, applied_a: Sequence[float] | np.ndarray) -> float:
    """The cold-to-hot strain range of a run (`y_cold - y_hot`, the model's `major_span`):
    the mean strain over the samples at the lowest currents minus the one at the highest
    (a tenth of the run each); 0 if either is empty."""
    u = np.asarray(applied_a, dtype=float)
    ok = np.isfinite(strain) & np.isfinite(u)
    if ok.sum() < 20:
        return 0.0
    order = np.argsort(u[ok], kind="stable")
    n = max(1, len(order) // 10)
    ys = strain[ok][order]
    return float(np.mean(ys[:n]) - np.mean(ys[-n:]))
