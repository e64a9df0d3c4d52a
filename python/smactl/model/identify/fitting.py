"""The fit: one network per FOR curve, assembled into a validated model (`fit`, `fit_from_log`),
with the search for the latent heat; and the model's curves as a table (`curve_table`).

**Latent heat.** With latent heat in the thermal model, the fit's temperatures take it from
the measured strain (`estimate_temperatures`, `fit_temperatures`; the log keeps the heat-only
estimate). The ramps are too slow to tell its size, so `fit` tries `LATENT_CANDIDATES` times the
given value (0 to 4/3), fits a model for each and keeps the one that predicts the check best,
run as the controller runs it (`CHECK_SETTINGS`, open loop, from the hot rest); the model's
provenance lists what was tried (`latent_heat`). A wire without latent heat gets 0.
"""

from __future__ import annotations

import itertools
import json
import os
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.config.models import default_model_path
from smactl.model.files import build_model, load_model
from smactl.model.identify.curves import (
    CurveData,
    extract_curves,
    fit_temperatures,
    monotone_strain,
    wire_direction,
)
from smactl.model.identify.data import IdentificationData, read_identification_log
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.openloop import check_rms, check_rows
from smactl.model.identify.schedule import IdentifySettings
from smactl.model.identify.thermal import with_latent_heat
from smactl.model.identify.thermalfit import estimate_stall

#: The latent heats `fit` tries, as multiples of the thermal model's.
LATENT_CANDIDATES = (0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0, 4.0 / 3.0)


def train_settings(settings: IdentifySettings) -> dict[str, Any]:
    """The `train_curve` settings identification uses: the core's defaults with `starts`."""
    return {**_core.train_default_settings(), "starts": int(settings.starts)}


def fit_curve(
    c: CurveData, train: Mapping[str, Any], direction: float | None = None
) -> dict[str, Any]:
    """One network, LM with several deterministic starts; the model file's curve entry. With a
    `direction` (see `wire_direction`) the network is trained on `monotone_strain`."""
    if len(c.temperature_c) < _core.MLP_N_WEIGHTS:
        raise IdentifyError(
            f"{c.kind.upper()} curve {c.index}: {len(c.temperature_c)} finite samples, a "
            f"network needs at least {_core.MLP_N_WEIGHTS}"
        )
    try:
        y = c.strain if direction is None else monotone_strain(c, direction)
        res = _core.train_curve(c.temperature_c.tolist(), y.tolist(), dict(train))
    except _core.SmactlError as e:
        raise IdentifyError(f"{c.kind.upper()} curve {c.index}: {e}") from e
    return {
        "level_c": c.level_c,
        "level_current_a": c.level_a,
        "weights": [float(w) for w in res["weights"]],  # type: ignore[union-attr]
        "rms": float(res["rms"]),  # type: ignore[arg-type]
        "samples": len(c.temperature_c),
    }


def fit(
    data: IdentificationData,
    provenance: Mapping[str, Any] | None = None,
    thermal: _core.ThermalParams | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> _core.Model:
    """One network per curve, assembled into a validated model.

    `thermal` refits on temperatures recomputed with other thermal parameters (stored in the
    model); by default the recorded estimate and its parameters are used. Levels must increase
    strictly within each family (they do when the reversal currents do: the temperature
    reached grows with the current); a curve that breaks the order is an error naming both.
    Curves are trained on `workers` threads (the core releases the GIL; default: up to 4, one
    per CPU); the result does not depend on it. `progress(done, total)` counts the curves
    trained (the latent-heat search's included)."""
    th = data.thermal if thermal is None else thermal
    check = check_rows(data)
    fits = len(LATENT_CANDIDATES) + 1 if check is not None and th.latent_heat_j_per_g > 0 else 1
    tick = _counter(progress, fits * 2 * data.settings.levels)  # FOA and FOD curves per fit
    if check is None or th.latent_heat_j_per_g <= 0.0:
        return _fit_with(data, th, provenance, workers, fit_temperatures(data, th), tick=tick)
    # The search trains with an eighth of the starts (the choice, not the curves, is what it
    # is for), then the chosen latent heat is fitted in full.
    quick = max(1, data.settings.starts // 8)
    tried = []
    for m in LATENT_CANDIDATES:
        th_h = with_latent_heat(th, th.latent_heat_j_per_g * m)
        temps = fit_temperatures(data, th_h)
        model = _fit_with(data, th_h, provenance, workers, temps, starts=quick, tick=tick)
        tried.append((check_rms(model, data, check, float(temps[check[0] - 1])), th_h, temps))
    best = min(range(len(tried)), key=lambda i: tried[i][0])  # ties: the first (less latent)
    _, chosen, temps = tried[best]
    search = {
        "method": f"the check predicted as in operation, for each candidate ({quick} starts)",
        "candidates_j_per_g": [h.latent_heat_j_per_g for _, h, _ in tried],
        "check_rms": [r for r, _, _ in tried],
        "chosen_j_per_g": chosen.latent_heat_j_per_g,
    }
    prov = {**(provenance or {}), "latent_heat": search}
    model = _fit_with(data, chosen, prov, workers, temps, tick=tick)
    stall = estimate_stall(model, data.settings.i_max_a, data.settings.ts)
    if stall is not None:
        raise IdentifyError(f"the fitted model is refused: {stall}")
    return model


def _fit_with(
    data: IdentificationData,
    th: _core.ThermalParams,
    provenance: Mapping[str, Any] | None,
    workers: int | None,
    temps: np.ndarray,
    starts: int | None = None,
    tick: Callable[[], None] = lambda: None,
) -> _core.Model:
    """`fit` with one set of thermal parameters and the temperatures they give
    (`fit_temperatures`), and, for the search, fewer LM starts; `tick()` after each curve."""
    train = train_settings(data.settings)
    if starts is not None:
        train["starts"] = starts
    tables: dict[str, list[dict[str, Any]]] = {"foa": [], "fod": []}
    curves = extract_curves(data, temps)
    direction = wire_direction(curves)
    n = workers if workers is not None else min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=max(1, n)) as pool:
        fitted = list(pool.map(lambda c: _ticked(fit_curve(c, train, direction), tick), curves))
    for c, entry in zip(curves, fitted, strict=True):
        tables[c.kind].append(entry)
    for kind, tab in tables.items():
        _sort_levels(kind, tab)
    prov: dict[str, Any] = {
        "tool": "smactl identify",
        "smactl_version": _core.__version__,
        "actuator": data.actuator,
        "backend": data.backend,
        "identify": data.settings.to_dict(),
        "train": train,
        "temperature": "thermal model (2.38) with measured V/I, as the controller estimates it",
        "curves": "strain made monotone in the wire's direction (isotonic regression)",
        "direction": direction,
        **(provenance or {}),
    }
    try:
        return build_model(th, tables["foa"], tables["fod"], prov)
    except ValueError as e:
        raise IdentifyError(f"the identified model does not validate: {e}") from e


def _counter(progress: Callable[[int, int], None] | None, total: int) -> Callable[[], None]:
    """A `tick()` that reports `progress(done, total)` (from any of the fit's threads)."""
    if progress is None:
        return lambda: None
    lock, done = threading.Lock(), [0]

    def tick() -> None:
        with lock:
            done[0] += 1
            progress(min(done[0], total), total)

    return tick


def _ticked(entry: dict[str, Any], tick: Callable[[], None]) -> dict[str, Any]:
    tick()
    return entry


def _sort_levels(kind: str, table: list[dict[str, Any]]) -> None:
    """Sorts one family's curve entries by reversal current; refuses levels that do not
    increase strictly with it (see `fit`)."""
    table.sort(key=lambda c: c["level_current_a"])
    for a, b in itertools.pairwise(table):
        if not b["level_c"] > a["level_c"]:
            raise IdentifyError(
                f"{kind.upper()} levels do not increase: {a['level_c']:.3f} C at "
                f"{a['level_current_a']:.4f} A, then {b['level_c']:.3f} C at "
                f"{b['level_current_a']:.4f} A (reversal currents too close?)"
            )


def fit_from_log(
    path: str | Path,
    thermal: _core.ThermalParams | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> _core.Model:
    """Refits a recorded identification (see `read_identification_log`, `fit`)."""
    data = read_identification_log(path)
    return fit(data, {"log": Path(path).name, **(provenance or {})}, thermal)


def load_default_model() -> _core.Model:
    """The built-in model (see `default_model_path`), validated."""
    return load_model(default_model_path())


def curve_table(model: _core.Model) -> list[dict[str, Any]]:
    """The model's curves as rows (kind, index, level_c, level_current_a, samples, rms)."""
    doc = json.loads(model.to_json())
    return [
        {"kind": kind, "index": i, **{k: c.get(k) for k in ("level_c", "level_current_a")}}
        | {"samples": c["samples"], "rms": c["rms"]}
        for kind in ("fod", "foa")
        for i, c in enumerate(doc[kind]["curves"])
    ]
