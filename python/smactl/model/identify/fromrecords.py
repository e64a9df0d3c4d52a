"""Identification from whatever recordings a bench has (`fit_records`): a major loop alone,
steps, ramps, partial or repeated reversal curves, random input, in any input kind.

1. The temperature of every record is estimated from its input by the thermal model, as the
   controller estimates it (`estimate_temperatures`, heat only).
2. The first-order branches are found in it (`branches`), tied levels pooled, and one network
   fitted per branch (monotone in the wire's direction by default; `shape="free"` follows the
   data, and either way the residual the monotone shape leaves is reported).
3. **Where the data hold no curve** the family is filled with curves derived from the two
   major branches by the scaled-major rule (`derived_weights`): the branch from a reversal at
   `T_r` is the major branch of its direction scaled to run from the reversal point to where
   the major loop closes, `y(T) = y_r + b (f(T) - f(T_r))` with `b` chosen so that it ends on the
   major loop where it was measured (FOA: `b = (f_desc(T_hot) - f_desc(T_r)) / (f_asc(T_hot) -
   f_asc(T_r))`, from the reversal on the descending branch to the top; FOD: `b = (f_asc(T_cold)
   - f_asc(T_r)) / (f_desc(T_cold) - f_desc(T_r))`, down to the rest), clipped to [0, 1]. The
   networks' output is linear, so a derived curve is the major network with its output
   weights times `b`: exact, not refitted. Each derived curve says `rule = "scaled_major"`
   in the model file; `provenance.form` says how many of each family were measured and
   derived.
4. **With a measured temperature** in any record, h0, h2, the mass and the latent heat are
   fitted to it first (`thermalfit.fit_thermal`). **From strain alone** the thermal time
   constant `m c_p / (h A l)` is fitted (the mass moved, the heating gain kept) jointly with
   the curves: each candidate refits the curves and is scored by the open-loop prediction of
   the fit records; the gain is confounded with the
   curves' temperature scale (the networks absorb it), so it is kept, and the score's
   sensitivity to both is reported (`provenance.thermal_fit`).
5. A model whose temperature estimate cannot move (`thermalfit.estimate_stall`: a latent heat
   over a major loop that spans almost nothing) is refused.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smactl import _core
from smactl.model.files import build_model
from smactl.model.identify.branches import (
    Branch,
    coverage,
    covered_fraction,
    find_branches,
    pool,
)
from smactl.model.identify.curves import CurveData, monotone_strain, wire_direction
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.fitting import fit_curve
from smactl.model.identify.openloop import npm_predict
from smactl.model.identify.records import Recording
from smactl.model.identify.thermal import estimate_temperatures
from smactl.model.identify.thermalfit import estimate_stall, fit_thermal

#: The time constant's search range, times the prior's.
SEARCH = (0.2, 5.0)
#: A fit that changes by less than this share for a 10 % change of the time constant does not
#: determine it.
FLAT = 0.01
#: The derivation rule's name in the model file.
RULE = "scaled_major"
SHAPES = ("monotone", "free")


@dataclass(frozen=True)
class RecordsFitSettings:
    """How `fit_records` cuts and fits (fractions are of the data's temperature range)."""

    #: Curves per family the derived family is laid out on (the measured ones keep theirs).
    levels: int = 13
    #: LM starts per curve (the time-constant search uses an eighth).
    starts: int = 8
    #: "monotone" (default) or "free": whether the curves follow a non-monotone branch.
    shape: str = "monotone"
    #: Fit the thermal time constant from the strain (when no temperature is measured).
    time_constant: bool = True
    #: The rest states: within this share of the range of the coldest / hottest estimate.
    rest_frac: float = 0.05
    #: Levels closer than this share are one (pooled).
    tie_frac: float = 0.03
    #: The turning points' deadband.
    eps_frac: float = 0.005

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise IdentifyError(f"shape {self.shape!r}: expected one of {SHAPES}")
        if not (3 <= self.levels <= 64):
            raise IdentifyError(
                f"levels {self.levels}: expected 3 to 64 (a family needs two curves)"
            )
        if self.starts < 1:
            raise IdentifyError(f"starts {self.starts}: expected at least 1")


@dataclass
class RecordsFit:
    """The fitted model and what the fit found."""

    model: _core.Model
    #: Per family: measured (pooled) curves, derived curves.
    form: dict[str, dict[str, int]]
    #: Per family: the (level, temperature) grid the measured branches covered, and its share.
    grids: dict[str, np.ndarray]
    covered: dict[str, float]
    #: The branches the curves were fitted on.
    branches: list[Branch]
    #: Per fit record: the open-loop RMS of the final model (strain).
    open_loop_rms: dict[str, float]
    #: The residual the monotone shape leaves per curve (RMS, max), strain.
    shape_residual: dict[str, tuple[float, float]]
    thermal_fit: dict[str, Any] = field(default_factory=dict)
    cold_c: float = math.nan
    hot_c: float = math.nan
    #: -1: the strain falls as the wire heats (a wire that contracts), +1: it rises.
    direction: float = -1.0


def _temps(th: _core.ThermalParams, recs: Sequence[Recording]) -> list[np.ndarray]:
    """Each record's temperature estimate; with latent heat, taken from the measured strain
    (as `fit_temperatures` does: there is no model yet)."""
    latent = th.latent_heat_j_per_g > 0.0
    return [
        estimate_temperatures(th, r.ts, r.applied, r.resistance_ohm, r.strain if latent else None)
        for r in recs
    ]


def _cut(
    recs: Sequence[Recording], temps: Sequence[np.ndarray], s: RecordsFitSettings
) -> tuple[dict[str, list[Branch]], float, float]:
    cold = min(float(np.nanmin(t)) for t in temps)
    hot = max(float(np.nanmax(t)) for t in temps)
    span = hot - cold
    if not (math.isfinite(span) and span > 1.0):
        raise IdentifyError(
            f"the records' estimated temperature spans {span:.3g} K ({cold:.1f} to {hot:.1f} C): "
            "nothing was heated (is the input in the model's unit, the thermal model right?)"
        )
    rest = s.rest_frac * span
    found: list[Branch] = []
    for r, t in zip(recs, temps, strict=True):
        found += find_branches(
            r.name, t, r.strain, r.applied, cold + rest, hot - rest, s.eps_frac * span
        )
    fam = {k: pool([b for b in found if b.kind == k], s.tie_frac * span) for k in ("foa", "fod")}
    fam = {k: [b for b in v if len(b) >= _core.MLP_N_WEIGHTS] for k, v in fam.items()}
    if not fam["foa"] or not fam["foa"][0].major:
        raise IdentifyError(
            "the records hold no heating from the cold rest (the major ascending branch): record "
            "the wire heated from ambient at least once"
        )
    if not fam["fod"] or not fam["fod"][-1].major:
        raise IdentifyError(
            "the records hold no cooling from their hottest state (the major descending "
            "branch): record the wire cooling back from full contraction at least once"
        )
    return fam, cold, hot


def _curve(b: Branch, i: int) -> CurveData:
    return CurveData(b.kind, i, b.level_input, b.k_start, b.k_end, b.temperature_c, b.strain)


def derived_weights(
    kind: str,
    level_c: float,
    w_asc: Sequence[float],
    w_desc: Sequence[float],
    cold_c: float,
    hot_c: float,
) -> list[float]:
    """The scaled-major rule (module doc, 3.): the weights of the curve of family `kind` at
    `level_c`, from the major ascending (`w_asc`) and descending (`w_desc`) networks."""

    def f_asc(t: float) -> float:
        return _core.mlp_value(list(w_asc), t)

    def f_desc(t: float) -> float:
        return _core.mlp_value(list(w_desc), t)

    # b = (where the major loop closes - the reversal point) / (the base curve's own travel
    # there): the loop closes at the measured ends, the top of the descending branch and the
    # rest the ascending one starts from (the other ends are extrapolated where a record ended
    # before the wire had cooled).
    if kind == "foa":
        num = f_desc(hot_c) - f_desc(level_c)
        den, base = f_asc(hot_c) - f_asc(level_c), w_asc
    else:
        num = f_asc(cold_c) - f_asc(level_c)
        den, base = f_desc(cold_c) - f_desc(level_c), w_desc
    b = num / den if abs(den) > 1e-12 else 0.0
    b = min(1.0, max(0.0, b)) if math.isfinite(b) else 0.0
    w = [float(x) for x in base]
    w[4] *= b
    w[5] *= b
    return w


def _grid(kind: str, cold: float, hot: float, n: int) -> list[float]:
    step = (hot - cold) / (n - 1)
    idx = range(n - 1) if kind == "foa" else range(1, n)
    return [cold + i * step for i in idx]


def _tables(
    fam: dict[str, list[Branch]],
    fitted: dict[str, list[dict[str, Any]]],
    cold: float,
    hot: float,
    n: int,
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, dict[str, int]]]:
    """The measured curves and, in the gaps, the derived ones, by increasing level."""
    w_asc, w_desc = fitted["foa"][0]["weights"], fitted["fod"][-1]["weights"]
    half = (hot - cold) / (n - 1) / 2
    tables, form = {}, {}
    for kind in ("foa", "fod"):
        rows = list(fitted[kind])
        measured = [b.level_c for b in fam[kind]]
        derived = [x for x in _grid(kind, cold, hot, n) if all(abs(x - m) > half for m in measured)]
        for level in derived:
            w = derived_weights(kind, level, w_asc, w_desc, cold, hot)
            rows.append({"level_c": level, "rule": RULE, "weights": w, "rms": 0.0, "samples": 0})
        rows.sort(key=lambda c: c["level_c"])
        tables[kind] = rows
        form[kind] = {"measured": len(fitted[kind]), "derived": len(derived)}
    return tables, form


def _fit_curves(
    fam: dict[str, list[Branch]], s: RecordsFitSettings, starts: int, workers: int
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, tuple[float, float]], float]:
    """The networks of every pooled branch, the residual the monotone shape leaves per curve,
    and the wire's direction."""
    train = {**_core.train_default_settings(), "starts": starts}
    direction = wire_direction([b for v in fam.values() for b in v])
    curves = [(k, _curve(b, i)) for k in ("foa", "fod") for i, b in enumerate(fam[k])]
    mono = None if s.shape == "free" else direction
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool_:
        entries = list(pool_.map(lambda kc: fit_curve(kc[1], train, mono), curves))
    fitted: dict[str, list[dict[str, Any]]] = {"foa": [], "fod": []}
    residual = {}
    for (kind, c), e in zip(curves, entries, strict=True):
        e.pop("level_current_a", None)
        e["level_input"] = c.level_a
        fitted[kind].append(e)
        left = c.strain - monotone_strain(c, direction)
        residual[f"{kind}{c.index}"] = (float(np.sqrt(np.mean(left**2))), float(np.abs(left).max()))
    return fitted, residual, direction


def _assemble(
    th: _core.ThermalParams,
    recs: Sequence[Recording],
    s: RecordsFitSettings,
    starts: int,
    workers: int,
    provenance: dict[str, Any],
) -> tuple[_core.Model, dict[str, Any]]:
    temps = _temps(th, recs)
    fam, cold, hot = _cut(recs, temps, s)
    fitted, residual, direction = _fit_curves(fam, s, starts, workers)
    tables, form = _tables(fam, fitted, cold, hot, s.levels)
    for rows in tables.values():
        for row in rows:
            row.pop("level_input", None)
    prov = {**provenance, "form": _form_text(form), "direction": direction}
    try:
        model = build_model(th, tables["foa"], tables["fod"], prov)
    except ValueError as e:
        raise IdentifyError(f"the identified model does not validate: {e}") from e
    return model, {
        "fam": fam,
        "direction": direction,
        "form": form,
        "residual": residual,
        "temps": temps,
        "cold": cold,
        "hot": hot,
    }


def _form_text(form: dict[str, dict[str, int]]) -> dict[str, Any]:
    out: dict[str, Any] = {"rule": RULE}
    for kind, f in form.items():
        out[kind] = {
            **f,
            "form": "measured"
            if f["derived"] == 0
            else "derived"
            if f["measured"] <= 1
            else "measured + derived",
        }
    return out


def open_loop_errors(
    model: _core.Model, recs: Sequence[Recording], temps: Sequence[np.ndarray] | None = None
) -> dict[str, float]:
    """Per record: the RMS of the open-loop prediction (from the cold rest) against the
    measured strain."""
    temps = _temps(model.thermal, recs) if temps is None else temps
    out = {}
    for r, t in zip(recs, temps, strict=True):
        y = npm_predict(model, t, float(t[0]))
        ok = np.isfinite(y) & np.isfinite(r.strain)
        out[r.name] = float(np.sqrt(np.mean((y[ok] - r.strain[ok]) ** 2))) if ok.any() else math.nan
    return out


def _score(model: _core.Model, recs: Sequence[Recording], temps: Sequence[np.ndarray]) -> float:
    errs = open_loop_errors(model, recs, temps)
    n = [int(np.isfinite(r.strain).sum()) for r in recs]
    return float(np.sqrt(sum(e * e * k for e, k in zip(errs.values(), n, strict=True)) / sum(n)))


def with_scaled(
    th: _core.ThermalParams, mass: float = 1.0, gain: float = 1.0
) -> _core.ThermalParams:
    """`th` with its mass times `mass` (the time constant moves with it) and its heating gain
    times `gain` (the convection divided by it, the mass too, so the time constant stays)."""
    import json

    doc = json.loads(th.to_json())
    doc["mass_g"] *= mass / gain
    doc["h0"] /= gain
    doc["h2"] /= gain
    return _core.ThermalParams.from_json(json.dumps(doc))


def time_constant_s(th: _core.ThermalParams) -> float:
    """The thermal time constant at ambient, `m c_p / (h A l)` with `h = h0 + h2 T_a^2` (s)."""
    h = th.h0 + th.h2 * th.ambient_c**2
    return th.mass_g * th.cp_j_per_g_k / (h * math.pi * th.diameter_m * th.length_m)


def _golden(
    f: Callable[[float], float], lo: float, hi: float, iters: int
) -> tuple[float, list[tuple[float, float]]]:
    """Minimises `f` over [lo, hi] (golden section); the best x and every (x, f(x)) tried."""
    g = (math.sqrt(5) - 1) / 2
    tried: list[tuple[float, float]] = []

    def ev(x: float) -> float:
        v = f(x)
        tried.append((x, v))
        return v

    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = ev(c), ev(d)
    for _ in range(iters):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = ev(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = ev(d)
    best = min(tried, key=lambda p: p[1])
    return best[0], tried


def fit_records(
    recordings: Sequence[Recording],
    thermal: _core.ThermalParams,
    settings: RecordsFitSettings | None = None,
    provenance: dict[str, Any] | None = None,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> RecordsFit:
    """A model from `recordings` (the held-out ones left out) on the prior `thermal` (its
    input kind must be the records'); see the module doc."""
    s = settings or RecordsFitSettings()
    recs = [r for r in recordings if not r.held_out]
    if not recs:
        raise IdentifyError("every record is held out: nothing to fit from")
    kinds = {r.input_kind for r in recs}
    if kinds != {thermal.input}:
        raise IdentifyError(
            f"the records are driven by {sorted(kinds)}, the thermal model by {thermal.input!r}"
        )
    n = workers if workers is not None else min(4, os.cpu_count() or 1)
    say = progress or (lambda _m: None)
    prov: dict[str, Any] = {
        "tool": "smactl fit",
        "smactl_version": _core.__version__,
        "records": [r.name for r in recs],
        "held_out": [r.name for r in recordings if r.held_out],
        "sources": [r.source for r in recs],
        "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
        "temperature": "thermal model (2.38) from the recorded input, as the controller "
        "estimates it",
        "identify": _input_range(recs),
        **(provenance or {}),
    }
    th = thermal
    tfit: dict[str, Any] = {"identified": "nothing (the prior thermal parameters kept)"}
    if s.time_constant and any(r.has_temperature for r in recs):
        say("thermal parameters: fitting to the measured temperature")
        th, tfit = fit_thermal(recs, thermal)
        tfit["time_constant_s"] = time_constant_s(th)
    elif s.time_constant:
        quick = max(1, s.starts // 8)

        def score(log_m: float, gain: float = 1.0) -> float:
            cand = with_scaled(thermal, math.exp(log_m), gain)
            try:
                m, aux = _assemble(cand, recs, s, quick, n, prov)
            except IdentifyError:
                return math.inf
            return _score(m, recs, aux["temps"])

        say("thermal time constant: searching")
        lo, hi = math.log(SEARCH[0]), math.log(SEARCH[1])
        best, tried = _golden(score, lo, hi, 10)
        base = score(best)
        sens = {
            "time_constant_x0.9": score(best + math.log(0.9)) / base,
            "time_constant_x1.1": score(best + math.log(1.1)) / base,
            "gain_x0.8": score(best, 0.8) / base,
            "gain_x1.25": score(best, 1.25) / base,
        }
        edge = min(best - lo, hi - best) < 0.05 * (hi - lo)
        flat = max(sens["time_constant_x0.9"], sens["time_constant_x1.1"]) < 1.0 + FLAT
        found = not (edge or flat)
        th = with_scaled(thermal, math.exp(best)) if found else thermal
        what = (
            "the thermal time constant m c_p / (h A l), from the strain alone (the heating "
            "gain is confounded with the curves' temperature scale: kept)"
            if found
            else "nothing: these records do not determine the thermal time constant (the "
            + ("best fit is at the search's bound" if edge else "fit hardly changes with it")
            + "); the prior's is kept: record steps the wire follows to the end, or log a "
            "temperature"
        )
        tfit = {
            "identified": what,
            "method": f"golden section over the mass, curves refitted ({quick} starts) and "
            "scored by the open-loop RMS of the fit records",
            "time_constant_s": time_constant_s(th),
            "prior_time_constant_s": time_constant_s(thermal),
            "mass_factor": math.exp(best) if found else 1.0,
            "score_rms": base,
            "tried": [[time_constant_s(with_scaled(thermal, math.exp(x))), v] for x, v in tried],
            "sensitivity": sens,
        }
    say("fitting the curves")
    prov["thermal_fit"] = tfit
    model, aux = _assemble(th, recs, s, s.starts, n, prov)
    stall = estimate_stall(model, prov["identify"]["i_max_a"], recs[0].ts)
    if stall is not None:
        raise IdentifyError(f"the fitted model is refused: {stall}")
    grids = coverage([b for v in aux["fam"].values() for b in v], aux["cold"], aux["hot"])
    return RecordsFit(
        model=model,
        form=aux["form"],
        grids=grids,
        covered={k: covered_fraction(g, k) for k, g in grids.items()},
        branches=[b for v in aux["fam"].values() for b in v],
        open_loop_rms=open_loop_errors(model, recs, aux["temps"]),
        shape_residual=aux["residual"],
        thermal_fit=tfit,
        cold_c=aux["cold"],
        hot_c=aux["hot"],
        direction=aux["direction"],
    )


def _input_range(recs: Sequence[Recording]) -> dict[str, float]:
    lo = min(float(np.nanmin(r.applied)) for r in recs)
    hi = max(float(np.nanmax(r.applied)) for r in recs)
    return {"i_min_a": lo, "i_max_a": hi}
