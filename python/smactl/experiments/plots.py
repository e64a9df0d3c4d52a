"""The report's and `smactl replay`'s figures, drawn from arrays (never from files) into PNGs.

Matplotlib's Agg canvas only (no pyplot, no display, no global state), so it runs headless, in
threads and under pytest. Units on the axes: strain and its errors in %, temperature in C,
current in mA, time in s, loop timing in microseconds. Every function writes one PNG to `out`
and returns its path; series that are entirely non-finite are left out (and out of the legend).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from smactl.model.identify.branches import covered_fraction

#: Resolution of every PNG, dots per inch.
DPI = 110
#: Width of every figure, inches (990 px at `DPI`).
WIDTH_IN = 9.0

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]
#: One identification curve: (kind "fod" | "foa", temperature C, measured strain, fitted strain).
Curve = tuple[str, ArrayLike, ArrayLike, ArrayLike]

_MEASURED, _NPM, _ANPM, _REF = "tab:blue", "tab:red", "tab:green", "black"


def _f(x: ArrayLike | None) -> Array:
    return np.asarray([] if x is None else x, dtype=float)


def _has(x: ArrayLike | None) -> TypeGuard[ArrayLike]:
    return x is not None and bool(np.any(np.isfinite(_f(x))))


def _pct(x: ArrayLike) -> Array:
    return 100.0 * _f(x)


def _diff(a: ArrayLike, b: ArrayLike) -> Array:
    with np.errstate(invalid="ignore"):
        return _f(a) - _f(b)


def _rms(err: ArrayLike) -> float:
    e = _f(err)
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2))) if len(e) else math.nan


def _figure(
    rows: int = 1, cols: int = 1, height: float = 4.2, **kw: Any
) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(WIDTH_IN, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **kw)
    return fig, axes.ravel()


def _save(fig: Figure, out: PathLike) -> Path:
    p = Path(out)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=DPI, format="png")
    return p


def _finish(ax: Axes, xlabel: str | None, ylabel: str) -> None:
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small", framealpha=0.85)


def _strain_label(name: str, err: ArrayLike | None = None) -> str:
    return f"{name} (RMS error {_rms(err):.2e} strain)" if err is not None else name


def hysteresis(
    temperature: ArrayLike,
    strain: ArrayLike,
    strain_pred: ArrayLike | None = None,
    *,
    out: PathLike,
    title: str = "Strain against temperature (hysteresis loops)",
    label: str = "measured",
    pred_label: str = "ANPM prediction",
    temperature_label: str = "temperature (C)",
) -> Path:
    """Strain against temperature: the measured loops and, if given, the predicted ones
    (thesis Fig 2.15)."""
    fig, (ax,) = _figure(height=5.0)
    temp = _f(temperature)
    ax.plot(temp, _pct(strain), color=_MEASURED, lw=0.9, label=label)
    if _has(strain_pred):
        ax.plot(temp, _pct(strain_pred), "--", color=_NPM, lw=1.1, label=pred_label)
    ax.set_title(title)
    _finish(ax, temperature_label, "strain (%)")
    return _save(fig, out)


def tracking(
    t: ArrayLike,
    setpoint: ArrayLike,
    strain_true: ArrayLike,
    strain_measured: ArrayLike | None = None,
    *,
    out: PathLike,
    title: str = "Strain tracking",
    true_label: str = "strain (true)",
) -> Path:
    """Reference and strain against time (thesis Figs 2.21-2.24): the true strain as a line,
    the measured one (noisy) as dots."""
    fig, (ax,) = _figure()
    tt = _f(t)
    if _has(strain_measured):
        ax.plot(tt, _pct(strain_measured), ".", color="0.6", ms=1.5, label="strain (measured)")
    ax.plot(
        tt,
        _pct(strain_true),
        color=_MEASURED,
        lw=1.1,
        label=_strain_label(true_label, _diff(strain_true, setpoint)),
    )
    ax.plot(tt, _pct(setpoint), "--", color=_REF, lw=1.0, label="reference")
    ax.set_title(title)
    _finish(ax, "time (s)", "strain (%)")
    return _save(fig, out)


def error(
    t: ArrayLike,
    err: ArrayLike | Mapping[str, ArrayLike],
    *,
    out: PathLike,
    title: str = "Tracking error",
    ylabel: str = "error (% strain)",
) -> Path:
    """One or several error traces (strain, a fraction; drawn in %) against time, each
    labelled with its RMS."""
    fig, (ax,) = _figure(height=3.6)
    series = err.items() if isinstance(err, Mapping) else [("error", err)]
    tt = _f(t)
    for name, e in series:
        if _has(e):
            ax.plot(tt, _pct(e), lw=0.9, label=f"{name} (RMS {_rms(e):.2e} strain)")
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_title(title)
    _finish(ax, "time (s)", ylabel)
    return _save(fig, out)


def current(
    t: ArrayLike,
    command_a: ArrayLike,
    *,
    measured_a: ArrayLike | None = None,
    limits_a: tuple[float, float] | None = None,
    out: PathLike,
    title: str = "Control current",
) -> Path:
    """Commanded (and measured) current against time, in mA, with the clamp limits dotted."""
    fig, (ax,) = _figure(height=3.6)
    tt = _f(t)
    if _has(measured_a):
        ax.plot(tt, 1e3 * _f(measured_a), color="0.6", lw=0.8, label="measured")
    ax.plot(tt, 1e3 * _f(command_a), color="tab:purple", lw=1.0, label="commanded")
    for lim in limits_a or ():
        ax.axhline(1e3 * lim, ls=":", color="0.3", lw=0.8)
    ax.set_title(title)
    _finish(ax, "time (s)", "current (mA)")
    return _save(fig, out)


def prediction(
    t: ArrayLike,
    measured: ArrayLike,
    npm: ArrayLike,
    anpm: ArrayLike,
    *,
    out: PathLike,
    title: str = "Open-loop NPM and one-step ANPM predictions",
    measured_label: str = "measured",
) -> Path:
    """Thesis Figs 2.13/2.14 in one: (a) measured strain with the open-loop NPM and the
    one-step-ahead ANPM predictions, (b) NPM error, (c) ANPM error (errors = predicted -
    measured)."""
    fig, (a, b, c) = _figure(3, 1, height=7.8, sharex=True)
    tt, y = _f(t), _f(measured)
    e_npm, e_anpm = _diff(npm, y), _diff(anpm, y)
    a.plot(tt, _pct(y), color=_MEASURED, lw=1.2, label=measured_label)
    a.plot(tt, _pct(npm), "--", color=_NPM, lw=1.0, label="NPM (open loop)")
    a.plot(tt, _pct(anpm), ":", color=_ANPM, lw=1.2, label="ANPM (one step ahead)")
    a.set_title(title)
    _finish(a, None, "strain (%)")
    for ax, e, name, col in ((b, e_npm, "NPM", _NPM), (c, e_anpm, "ANPM", _ANPM)):
        ax.plot(tt, _pct(e), color=col, lw=0.8, label=f"{name} error (RMS {_rms(e):.2e} strain)")
        ax.axhline(0.0, color="0.3", lw=0.6)
        _finish(ax, "time (s)" if ax is c else None, "error (% strain)")
    return _save(fig, out)


def lateness(
    t: ArrayLike,
    lateness_us: ArrayLike,
    overrun: ArrayLike,
    *,
    out: PathLike,
    title: str = "Loop timing",
) -> Path:
    """Lateness of each period against time (overruns marked) and its histogram with the
    median, 99th percentile and maximum."""
    fig, (a, b) = _figure(1, 2, height=3.8, width_ratios=[2.2, 1.0])
    tt, late = _f(t), _f(lateness_us)
    over = np.asarray(overrun, dtype=bool).reshape(-1)
    a.plot(tt, late, color="tab:blue", lw=0.7, label="lateness")
    if over.any():
        a.plot(tt[over], late[over], "v", color="tab:red", ms=4, label=f"overrun ({over.sum()})")
    a.set_title(title)
    _finish(a, "time (s)", "lateness (us)")
    ok = late[np.isfinite(late)]
    if len(ok):
        b.hist(ok, bins=60, color="tab:blue", log=True)
        p50, p99, mx = np.percentile(ok, 50), np.percentile(ok, 99), ok.max()
        for v, ls, name in ((p50, "-", "median"), (p99, "--", "p99"), (mx, ":", "max")):
            b.axvline(v, color="black", ls=ls, lw=0.9, label=f"{name} {v:.0f} us")
    b.set_title("distribution")
    _finish(b, "lateness (us)", "periods")
    return _save(fig, out)


def for_curves(
    curves: Sequence[Curve],
    *,
    out: PathLike,
    title: str = "Identification: FOR curves and their networks",
) -> Path:
    """Measured first-order reversal curves (dotted blue) and their network fits (solid
    green), FOD on the left, FOA on the right (thesis Fig 2.11)."""
    fig, axes = _figure(1, 2, height=4.6, sharey=True)
    names = {"fod": "(a) FOD curves (cooling)", "foa": "(b) FOA curves (heating)"}
    for ax, kind in zip(axes, ("fod", "foa"), strict=True):
        first = True
        for k, temp, y, fit in curves:
            if k != kind:
                continue
            ax.plot(
                _f(temp), _pct(y), ":", color=_MEASURED, lw=1.4, label="measured" if first else None
            )
            ax.plot(
                _f(temp), _pct(fit), "-", color=_ANPM, lw=1.0, label="network" if first else None
            )
            first = False
        ax.set_title(names[kind])
        _finish(ax, "temperature (C)", "strain (%)" if kind == "fod" else "")
    fig.suptitle(title)
    return _save(fig, out)


def predictions(
    t: ArrayLike,
    measured: ArrayLike,
    predicted: Mapping[str, ArrayLike],
    current_a: ArrayLike,
    *,
    out: PathLike,
    title: str = "Predictions of a recorded run",
    reference: ArrayLike | None = None,
    input_kind: str = "current",
) -> Path:
    """`smactl predict`: (a) the measured strain (and the true one, when known) with each
    predictor's strain, (b) each predictor's error against the reference (the true strain if
    given, else the measured), (c) the recorded input (`input_kind`: current in mA, a PWM
    duty in %, a voltage in V, a power in W)."""
    fig, (a, b, c) = _figure(3, 1, height=8.4, sharex=True)
    tt, y = _f(t), _f(measured)
    ref = _f(reference) if _has(reference) else y
    a.plot(tt, _pct(y), color=_MEASURED, lw=1.2, label="measured")
    if _has(reference):
        a.plot(tt, _pct(ref), color=_REF, lw=0.8, label="true")
    styles = ["--", ":", "-.", (0, (1, 3))]
    colours = [_NPM, _ANPM, "tab:purple", "tab:gray"]
    for (name, series), ls, col in zip(predicted.items(), styles, colours, strict=False):
        if not _has(series):
            continue
        a.plot(tt, _pct(series), linestyle=ls, color=col, lw=1.0, label=name)
        e = _diff(series, ref)
        b.plot(tt, _pct(e), color=col, lw=0.8, label=f"{name} (RMS {_rms(e):.2e} strain)")
    a.set_title(title)
    _finish(a, None, "strain (%)")
    b.axhline(0.0, color="0.3", lw=0.6)
    _finish(b, None, "error (% strain)")
    scale, label, unit = INPUT_AXIS.get(input_kind, (1.0, f"commanded {input_kind}", ""))
    c.plot(tt, scale * _f(current_a), color="tab:orange", lw=0.9, label=label)
    _finish(c, "time (s)", f"{label.removeprefix('commanded ')} ({unit})" if unit else label)
    return _save(fig, out)


#: How an input kind is drawn: scale, legend, unit.
INPUT_AXIS = {
    "current": (1000.0, "commanded current", "mA"),
    "pwm": (100.0, "commanded duty", "%"),
    "voltage": (1.0, "commanded voltage", "V"),
    "power": (1.0, "commanded power", "W"),
}


def records_fit(
    grids: Mapping[str, ArrayLike],
    cold_c: float,
    hot_c: float,
    levels: Mapping[str, Sequence[tuple[float, bool]]],
    records: Sequence[tuple[str, ArrayLike, ArrayLike, ArrayLike]],
    *,
    out: PathLike,
    title: str = "Fit from records",
) -> Path:
    """`smactl fit` on records: (a, b) the part of the Preisach plane (level, temperature) each
    family's measured branches covered, with the curves' levels (measured filled, derived
    dotted); (c) each fit record's measured strain against the model's open-loop prediction."""
    fig = Figure(figsize=(WIDTH_IN, 7.6), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2)
    axes = [fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])]
    ext = (cold_c, hot_c, cold_c, hot_c)
    for ax, kind in zip(axes, ("foa", "fod"), strict=True):
        g = np.asarray(grids[kind], dtype=float)
        ax.imshow(g, origin="lower", extent=ext, cmap="Greens", vmin=0, vmax=1.5, aspect="auto")
        ax.plot([cold_c, hot_c], [cold_c, hot_c], color="0.4", lw=0.6)
        for lv, derived in levels.get(kind, []):
            ax.axhline(lv, color=_NPM if derived else _MEASURED, lw=0.5, ls=":" if derived else "-")
        ax.set_title(
            f"{kind.upper()}: covered {100 * covered_fraction(g, kind):.0f} %", fontsize="small"
        )
        ax.set_xlabel("temperature (C)")
        ax.set_ylabel("curve level (C)")
    ax = fig.add_subplot(grid[1, :])
    t0 = 0.0
    for name, t, y, pred in records:
        tt = _f(t) + t0
        ax.plot(tt, _pct(y), color=_MEASURED, lw=1.0)
        ax.plot(tt, _pct(pred), color=_NPM, lw=0.9, ls="--")
        ax.text(tt[0], float(np.nanmax(_pct(y))), name, fontsize="x-small", va="bottom")
        t0 = float(tt[-1]) + 1.0
    ax.plot([], [], color=_MEASURED, label="measured")
    ax.plot([], [], color=_NPM, ls="--", label="open-loop model")
    ax.set_title(title, fontsize="small")
    _finish(ax, "time, records one after another (s)", "strain (%)")
    return _save(fig, out)
