"""Figures of merit and the report of a set of runs, computed from their logs only (SPEC
sections 6 and 9): one implementation for `smactl demo` and `smactl replay`.

Every number comes from a `RunData` (a log read back), through `smactl.analysis`, against
`strain_true` when the log has it (a simulated plant), else against the measured `strain`.
Signals (see `smactl.runner`): `strain_pred` is the ANPM's one-step-ahead prediction of the
strain of its own period (made before that period's measurement updates the weights), and
`strain_pred_offline` the offline NPM run open loop; both are compared sample by sample with the
reference. Tracking figures cover the periods with a finite setpoint.

`write_report(out_dir, ReportSections(...))` writes `report.md` with its PNGs beside it; the
summary table puts smactl's numbers beside the thesis's (Srivastava 2016, SPEC section 9).
`figures_json(run)` is the machine-readable summary of one log for `smactl replay --json`.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, cast

import numpy as np

from smactl import _core, analysis
from smactl.runlog import ActuatorData, RunData

PathLike = str | os.PathLike[str]
Array = np.ndarray

#: The closed-loop experiments of `smactl demo`, in report order.
EXPERIMENTS: tuple[str, ...] = ("steps", "sine-0.05hz", "sine-0.1hz", "sine-0.05hz-disturbed")
#: Controllers in column order; others get their own column after these.
CONTROLLERS: tuple[str, ...] = ("anpmpc", "pid")
_COLUMN = {"anpmpc": "smactl ANPMPC", "pid": "PID", "oracle": "floor (oracle)"}
#: The oracle's name in the experiments' logs (`smactl.experiments.ORACLE`).
ORACLE = "oracle"
#: The summary's column of the ANPMPC's tracking figures over the floor's.
RATIO_COLUMN = "ANPMPC / floor"
KINDS: tuple[str, ...] = ("identification", "prediction", "steps", "tracking")

#: The thesis's measured numbers (SPEC section 9), in strain.
THESIS: dict[str, float] = {
    "npm_rms": 0.0085,  # NPM open loop, random input at 5/10/20 mA/s (Fig 2.13)
    "anpm_rms": 0.0001,  # ANPM one step ahead with strain feedback (Fig 2.14)
    "anpm_rms_measured": 0.0001,  # the same figure: the thesis scored it against its camera
    "steps.rms": 0.0007,  # ANPMPC step references over the entire range (Fig 2.21)
    "steps.staircase.rms": 0.0007,  # the same, beside the staircase when a run has one
    "sine-0.05hz-disturbed.rms": 0.0012,  # ANPMPC 0.05 Hz sine, disturbed (Fig 2.24)
}
_ORACLE_NOTE = (
    " The floor (oracle) column is a minimum-time bang-bang controller that reads the simulated"
    " wire's true strain (no noise, no model) with the same current limits and period: a"
    " figure near it is limited by the wire (heating and cooling rates), not by the controller;"
    " a thesis figure below it cannot be reached on this wire with these references. The"
    " ANPMPC / floor column is the ANPMPC's tracking figure over the floor's: how much of it is"
    " the controller's (1: none)."
)
_PRED_KEYS = (
    "npm_rms",
    "npm_max_error",
    "anpm_rms",
    "anpm_max_error",
    "corrected_rms",
    "anpm_rms_measured",
    "measured_floor_rms",
)
_THESIS_TEXT = {k: f"{v:g}" for k, v in THESIS.items()}  # as the thesis prints them


# -- the figures of merit --------------------------------------------------------------------


def infer_kind(run: RunData, actuator: str | None = None) -> str:
    """The run's kind from its `experiment` metadata, else from its signals: no setpoint ->
    identification (modes `identify-*`) or prediction; a piecewise-constant setpoint -> steps;
    else tracking."""
    exp = run.experiment or ""
    named = {"identification": "identification", "open-loop-random": "prediction", "steps": "steps"}
    if exp in named:
        return named[exp]
    if exp.startswith("sine"):
        return "tracking"
    a = run.actuator(actuator)
    sp = a.state["setpoint"]
    ok = np.isfinite(sp)
    if not ok.any():
        identify = any(str(m).startswith("identify") for m in a.state["mode"])
        return "identification" if identify else "prediction"
    changes = int(np.count_nonzero(np.diff(sp[ok]) != 0))
    return "steps" if changes <= max(1, ok.sum() // 100) else "tracking"


def _reference(a: ActuatorData) -> Array:
    return a.state[a.reference_key()]


def _filled_resistance(a: ActuatorData, rows: Array) -> Array | None:
    """The measured V/I resistance at `rows`, gaps filled by interpolation in time (None if
    never measured), for the Joule energy."""
    r, t = a.state["resistance_ohm"], a.t
    ok = np.isfinite(r) & np.isfinite(t)
    if not ok.any():
        return None
    return cast(Array, np.interp(t[rows], t[ok], r[ok]))


def prediction_figures(a: ActuatorData) -> dict[str, float]:
    """NPM (open loop) and ANPM (one step ahead) errors against the reference, and the one-step
    prediction the MPC works with: the ANPM's plus the output correction of the sample before
    (`bias` as logged then; nan for a log without it).

    Also the ANPM's error against the measured strain, as the thesis scored it, and the floor of
    any prediction scored so: the measured strain's own error against `strain_true` (what a
    predictor that knew the true strain would score; nan without `strain_true`). The sensor's
    noise at the predicted sample is not known at the time of the prediction."""
    ref, measured = _reference(a), a.state["strain"]
    npm, anpm = a.state["strain_pred_offline"], a.state["strain_pred"]
    floor = analysis.rms_error(measured, ref) if a.reference_key() == "strain_true" else math.nan
    bias = a.control.get("bias")
    if bias is not None and len(bias) == len(anpm) and len(anpm):
        corrected = anpm + np.concatenate([[np.nan], bias[:-1]])
    else:
        corrected = np.full(len(anpm), np.nan)
    return {
        "npm_rms": analysis.rms_error(npm, ref),
        "npm_max_error": analysis.max_error(npm, ref),
        "anpm_rms": analysis.rms_error(anpm, ref),
        "anpm_max_error": analysis.max_error(anpm, ref),
        "corrected_rms": analysis.rms_error(corrected, ref),
        "anpm_rms_measured": analysis.rms_error(anpm, measured),
        "measured_floor_rms": floor,
    }


def _closed_loop(a: ActuatorData, steps: bool) -> dict[str, float]:
    """Tracking and effort figures; the effort's `current_rms_a` and slew are in the input's
    unit (A for the current input), and with another input the energy is that of the logged
    `power_w` (the command's power by the model) rather than `command^2 R`."""
    rows = np.flatnonzero(np.isfinite(a.state["setpoint"]) & np.isfinite(a.t))
    if len(rows) == 0:
        return analysis.tracking_figures([], [], [], [], None, steps)
    out = analysis.tracking_figures(
        a.t[rows],
        _reference(a)[rows],
        a.state["setpoint"][rows],
        a.control["command_a"][rows],
        _filled_resistance(a, rows),
        steps=steps,
    )
    power = a.control.get("power_w")
    if power is not None and len(power) == len(a.t) and np.isfinite(power[rows]).any():
        p, t = power[rows], a.t[rows]
        ok = np.isfinite(p)
        out["energy_j"] = float(np.sum(0.5 * (p[ok][1:] + p[ok][:-1]) * np.diff(t[ok])))
    return out


def _span(a: ActuatorData) -> dict[str, float]:
    t = a.t[np.isfinite(a.t)]
    return {"samples": float(len(a)), "duration_s": float(t[-1] - t[0]) if len(t) else math.nan}


def lead_in_s(run: RunData) -> float:
    """The run's lead-in (the wire reaching its first setpoint from cold), which closed-loop
    figures leave out; 0 when the log does not say (`run` metadata `lead_in_s`)."""
    try:
        v = float(run.run_info.get("lead_in_s", 0.0))
    except ValueError:
        return 0.0
    return v if math.isfinite(v) and v > 0 else 0.0


def metrics_for_run(
    run: RunData,
    actuator: str | None = None,
    kind: str | None = None,
    window: tuple[float, float] | None = None,
) -> dict[str, float]:
    """The figures of merit of one actuator of a run (optionally of the periods with
    `window[0] <= t < window[1]`), by `kind` (see `KINDS`; inferred if None):
    prediction -> NPM/ANPM errors; steps/tracking -> RMS and max error, effort, the ANPM/NPM
    errors in closed loop, and for steps the settling figures; identification -> the FOR
    curves' fit errors (needs the model file attached to the log)."""
    kind = kind or infer_kind(run, actuator)
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    a = run.actuator(actuator)
    if window is None and kind in ("steps", "tracking"):
        window = (lead_in_s(run), math.inf)
    if window is not None:
        a = a.window(*window)
    out = _span(a)
    if kind == "identification":
        out.update(_identification_figures(run, a))
    elif kind == "prediction":
        out.update(prediction_figures(a))
    else:
        out.update(_closed_loop(a, steps=kind == "steps"))
        out.update(prediction_figures(a))
    return out


# -- identification: the FOR curves from the log, the networks from the attached model -------


@dataclass(frozen=True)
class ForCurve:
    """One identification curve as logged, with its network's values at the same
    temperatures (nan when the model has no such curve)."""

    kind: str
    index: int
    temperature_c: Array
    strain: Array
    strain_true: Array
    fitted: Array


def model_from_run(run: RunData) -> dict[str, Any] | None:
    """The model file attached to the log (an attachment holding a `smactl-model` JSON)."""
    for data in run.attachments.values():
        try:
            doc = json.loads(data)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(doc, dict) and doc.get("format") == "smactl-model":
            return doc
    return None


_IDENTIFY_MODE = re.compile(r"^identify-(?P<kind>fod|foa)-(?P<index>\d+)$")


def _segments(a: ActuatorData) -> Iterator[tuple[str, int, Array]]:
    """(kind, index, rows) of each identification curve's periods, from the `mode` column."""
    modes = a.state["mode"]
    start = 0
    for k in range(1, len(modes) + 1):
        if k == len(modes) or modes[k] != modes[start]:
            m = _IDENTIFY_MODE.match(str(modes[start]))
            if m:
                yield m["kind"], int(m["index"]), np.arange(start, k)
            start = k


def _network(model: Mapping[str, Any] | None, kind: str, index: int) -> list[float] | None:
    """The weights of curve `index` of a table (curves sorted by level, as the fit stores
    them, index i being the i-th reversal level)."""
    if model is None:
        return None
    curves = model.get(kind, {}).get("curves", [])
    ordered = sorted(curves, key=lambda c: c.get("level_current_a", c.get("level_c", 0.0)))
    return list(ordered[index]["weights"]) if 0 <= index < len(ordered) else None


def for_curves_from_run(
    run: RunData,
    actuator: str | None = None,
    model: Mapping[str, Any] | None = None,
    temperature_c: Array | None = None,
) -> list[ForCurve]:
    """The recorded FOR curves of an identification log: per `identify-KIND-I` segment, the
    part from the temperature's turning point on (the maximum for FOD, the minimum for FOA, as
    `smactl.model.identify` records it), and the attached (or given) model's network on it, on
    `temperature_c` (default: the fit's, `_fit_temperatures`)."""
    a = run.actuator(actuator)
    model = model if model is not None else model_from_run(run)
    temps = _fit_temperatures(run, a) if temperature_c is None else temperature_c
    out = []
    for kind, index, rows in _segments(a):
        temp = temps[rows]
        if not np.isfinite(temp).any():
            continue
        turn = int(np.nanargmax(temp) if kind == "fod" else np.nanargmin(temp))
        r = rows[turn:]
        t_c = temps[r]
        w = _network(model, kind, index)
        fitted = (
            np.array([_core.mlp_value(w, t) for t in t_c.tolist()])
            if w is not None
            else np.full(len(r), np.nan)
        )
        out.append(
            ForCurve(kind, index, t_c, a.state["strain"][r], a.state["strain_true"][r], fitted)
        )
    return out


def _fit_temperatures(run: RunData, a: ActuatorData) -> Array:
    """The temperatures the curves were fitted on: the logged estimate, or, when the attached
    model's thermal parameters have latent heat, the estimate with the latent heat taken from
    the logged strain (`smactl.model.identify.fit_temperatures`)."""
    from smactl.model import identify  # scipy: only for identification logs

    try:
        doc = json.loads(run.attachments.get(identify.ATTACHMENT, b"{}"))
        # The fitted model's parameters (its latent heat is the one the fit chose).
        model = model_from_run(run) or doc
        thermal = identify.thermal_from_json(json.dumps(model["thermal"]))
        ts = float(doc["settings"]["ts"])
    except (ValueError, KeyError, TypeError, identify.IdentifyError):
        return a.state["temperature_c"]
    if thermal.latent_heat_j_per_g <= 0.0 or "applied_a" not in a.state:
        return a.state["temperature_c"]
    s = a.state
    return identify.estimate_temperatures(
        thermal, ts, s["applied_a"], s["resistance_ohm"], s["strain"]
    )


def _identification_figures(run: RunData, a: ActuatorData) -> dict[str, float]:
    sub = RunData(actuators={"_": a}, attachments=run.attachments)
    curves = for_curves_from_run(sub, "_")
    fit = [analysis.rms_error(c.fitted, c.strain) for c in curves]
    fit_true = [analysis.rms_error(c.fitted, c.strain_true) for c in curves]
    nan = math.nan

    def agg(f: Callable[[Array], float], v: list[float]) -> float:
        x = np.asarray(v, dtype=float)
        return float(f(x[np.isfinite(x)])) if np.isfinite(x).any() else nan

    return {
        "curves": float(len(curves)),
        "fit_rms_mean": agg(np.mean, fit),
        "fit_rms_max": agg(np.max, fit),
        "fit_rms_true_mean": agg(np.mean, fit_true),
    }


# -- windows of the open-loop run ------------------------------------------------------------


@dataclass(frozen=True)
class Window:
    """A labelled part of a run: the periods with `t_start <= t < t_end`."""

    label: str
    t_start: float = -math.inf
    t_end: float = math.inf


def windows_from_events(run: RunData, code: str = "segment") -> list[Window]:
    """Windows marked in the log by `/events` messages with this `code`: each starts at its
    event's `t`, is labelled by its `message` (e.g. "5 mA/s"), and ends at the next one."""
    marks = [
        (float(e["t"]), str(e.get("message", "")))
        for e in run.events
        if e.get("code") == code and isinstance(e.get("t"), int | float)
    ]
    marks.sort(key=lambda m: m[0])
    ends = [m[0] for m in marks[1:]] + [math.inf] if marks else []
    return [Window(label, t0, t1) for (t0, label), t1 in zip(marks, ends, strict=True)]


# -- report sections -------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentificationSection:
    """The identification log; the model is the one attached to it unless given."""

    run: RunData
    actuator: str | None = None
    model: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class PredictionSection:
    """The open-loop log (random currents); `windows` default to its `segment` events (one
    per rate: 5, 10, 20 mA/s), else the whole run."""

    run: RunData
    actuator: str | None = None
    windows: Sequence[Window] = ()

    def parts(self) -> list[Window]:
        """The windows to report."""
        return list(self.windows) or windows_from_events(self.run) or [Window("whole run")]


@dataclass(frozen=True)
class ExperimentRun:
    """One closed-loop log: which experiment (`EXPERIMENTS`, or any name) and controller."""

    experiment: str
    controller: str
    run: RunData
    actuator: str | None = None


@dataclass
class ReportSections:
    """Everything a report shows; each part optional (replay passes one experiment)."""

    title: str = "smactl report"
    intro: str = ""
    identification: IdentificationSection | None = None
    prediction: PredictionSection | None = None
    experiments: Sequence[ExperimentRun] = ()
    loop_timing: bool = False  # draw each closed-loop run's loop lateness (hardware runs)
    notes: Sequence[str] = field(default_factory=list)
    #: Further sections, markdown, after the summary (the demo's force sensing).
    extra_md: Sequence[str] = ()


# -- formatting ------------------------------------------------------------------------------

#: How each metric is shown: (label, unit, scale, format).
_FORMATS: dict[str, tuple[str, str, float, str]] = {
    "rms": ("RMS error", "strain", 1.0, ".6f"),
    "max_error": ("max error", "strain", 1.0, ".6f"),
    "settling_time_s_mean": ("settling time, mean", "s", 1.0, ".2f"),
    "settling_time_s_max": ("settling time, max", "s", 1.0, ".2f"),
    "settled_rms": ("settled RMS error", "strain", 1.0, ".6f"),
    "unsettled_steps": ("steps that never settle", "", 1.0, ".0f"),
    "steps": ("steps", "", 1.0, ".0f"),
    "current_rms_a": ("current RMS", "mA", 1e3, ".1f"),
    "slew_a_per_s": ("current slew, mean of abs(du/dt)", "mA/s", 1e3, ".1f"),
    "energy_j": ("Joule energy", "J", 1.0, ".3f"),
    "npm_rms": ("NPM open loop, RMS error", "strain", 1.0, ".6f"),
    "npm_max_error": ("NPM open loop, max error", "strain", 1.0, ".6f"),
    "anpm_rms": ("ANPM one step ahead, RMS error", "strain", 1.0, ".6f"),
    "anpm_max_error": ("ANPM one step ahead, max error", "strain", 1.0, ".6f"),
    "corrected_rms": (
        "ANPM + output correction one step ahead (the MPC's prediction), RMS error",
        "strain",
        1.0,
        ".6f",
    ),
    "anpm_rms_measured": (
        "ANPM one step ahead against the measured strain (as the thesis scored it), RMS error",
        "strain",
        1.0,
        ".6f",
    ),
    "measured_floor_rms": (
        "floor of any prediction against the measured strain (the sensor's noise), RMS",
        "strain",
        1.0,
        ".6f",
    ),
    "samples": ("periods", "", 1.0, ".0f"),
    "duration_s": ("duration", "s", 1.0, ".1f"),
    "curves": ("curves", "", 1.0, ".0f"),
    "fit_rms_mean": ("network fit RMS error to the measured strain, mean", "strain", 1.0, ".6f"),
    "fit_rms_max": ("network fit RMS error to the measured strain, max", "strain", 1.0, ".6f"),
    "fit_rms_true_mean": ("network fit RMS error to the true strain, mean", "strain", 1.0, ".6f"),
}
DASH = "—"


def fmt(key: str, value: float | None) -> str:
    """A metric's value as the report prints it (scaled to its unit; n/a if not a number)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    _, _, scale, spec = _FORMATS.get(key, ("", "", 1.0, ".6g"))
    return format(value * scale, spec)


def label(key: str, prefix: str = "") -> str:
    """A metric's row label with its unit."""
    name, unit, _, _ = _FORMATS.get(key, (key, "", 1.0, ""))
    text = f"{prefix}: {name}" if prefix else name
    return f"{text} ({unit})" if unit else text


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


#: The figures of a closed-loop run that say how well it tracked (each reported beside the
#: oracle's floor, with the ratio, where the floor was run).
TRACKING_KEYS: tuple[str, ...] = ("rms", "max_error", "settled_rms")


def ratio_text(value: float, floor: float) -> str:
    """`value / floor` as the reports print it (n/a without both)."""
    ok = math.isfinite(value) and math.isfinite(floor) and floor > 0
    return f"{value / floor:.2f}" if ok else "n/a"


# -- the summary table -----------------------------------------------------------------------

_STEP_KEYS = ("settling_time_s_mean", "settling_time_s_max", "settled_rms", "unsettled_steps")
_EFFORT_KEYS = ("current_rms_a", "slew_a_per_s", "energy_j")


def _controllers(experiments: Sequence[ExperimentRun]) -> list[str]:
    seen = [e.controller.lower() for e in experiments]
    return list(CONTROLLERS) + [c for c in dict.fromkeys(seen) if c not in CONTROLLERS]


def _experiment_order(experiments: Sequence[ExperimentRun]) -> list[str]:
    names = list(dict.fromkeys(e.experiment for e in experiments))
    return [n for n in EXPERIMENTS if n in names] + [n for n in names if n not in EXPERIMENTS]


def _experiment_metrics(e: ExperimentRun) -> dict[str, float]:
    kind = "steps" if e.experiment == "steps" else infer_kind(e.run, e.actuator)
    kind = kind if kind in ("steps", "tracking") else "tracking"
    return metrics_for_run(e.run, e.actuator, kind)


def pooled_prediction(section: PredictionSection) -> dict[str, float]:
    """NPM/ANPM errors over all the section's windows together."""
    a = section.run.actuator(section.actuator)
    parts = [a.window(w.t_start, w.t_end) for w in section.parts()]
    joined = ActuatorData(
        {k: np.concatenate([p.state[k] for p in parts]) for k in a.state},
        {k: np.concatenate([p.control[k] for p in parts]) for k in a.control},
    )
    return prediction_figures(joined)


def _with_ratio(
    row: list[str], key: str, figs: Mapping[str, Mapping[str, float]], ctrls: Sequence[str]
) -> list[str]:
    """`row` with the "ANPMPC / floor" cell when the oracle was run (`ctrls` has it): the
    ratio for a tracking figure (`TRACKING_KEYS`), a dash for the others."""
    if ORACLE not in ctrls:
        return row
    mine, floor = figs.get("anpmpc", {}), figs.get(ORACLE, {})
    ok = key in TRACKING_KEYS and key in mine and key in floor
    return [*row, ratio_text(mine[key], floor[key]) if ok else DASH]


def summary_rows(sections: ReportSections) -> tuple[list[str], list[list[str]]]:
    """The summary table: metric | thesis | one column per controller, and when the oracle
    was run, the ANPMPC's tracking figures over the floor's (`ANPMPC / floor`)."""
    ctrls = _controllers(sections.experiments)
    header = ["metric", "thesis", *(_COLUMN.get(c, c.upper()) for c in ctrls)]
    if ORACLE in ctrls:
        header.append(RATIO_COLUMN)
    blank = [DASH] * (len(ctrls) - 1)
    rows: list[list[str]] = []
    if sections.prediction is not None:
        pred = pooled_prediction(sections.prediction)
        for key in _PRED_KEYS:
            row = [label(key) + " [model]", _THESIS_TEXT.get(key, DASH), fmt(key, pred[key])]
            rows.append(_with_ratio([*row, *blank], key, {}, ctrls))
    results = {
        (e.experiment, e.controller.lower()): _experiment_metrics(e) for e in sections.experiments
    }
    for exp in _experiment_order(sections.experiments):
        runs = [e for e in sections.experiments if e.experiment == exp]
        windows = windows_from_events(runs[0].run)
        parts = [w.label for w in windows] if len(windows) > 1 else []
        keys = ["rms", "max_error"] + (list(_STEP_KEYS) if exp == "steps" else [])
        figs = {c: results[(exp, c)] for c in ctrls if (exp, c) in results}
        for key in [*keys, *_EFFORT_KEYS]:
            vals = [fmt(key, figs[c][key]) if c in figs else DASH for c in ctrls]
            # A thesis figure given for one of the run's parts is shown there only.
            moved = any(f"{exp}.{part}.{key}" in THESIS for part in parts)
            thesis = DASH if moved else _THESIS_TEXT.get(f"{exp}.{key}", DASH)
            rows.append(_with_ratio([label(key, exp), thesis, *vals], key, figs, ctrls))
        rows += _part_rows(exp, runs, ctrls, parts)
    return header, rows


def part_metrics(
    run: RunData, actuator: str | None = None, kind: str | None = None
) -> dict[str, dict[str, float]]:
    """The figures of merit of each part of a run marked by `segment` events (the steps'
    staircase and jumps), each part from its start or the run's lead-in, whichever is later;
    empty for a run in one part. `kind`: as `metrics_for_run` (default: inferred)."""
    windows = windows_from_events(run)
    if len(windows) < 2:
        return {}
    kind = kind or infer_kind(run, actuator)
    lead = lead_in_s(run)
    return {
        w.label: metrics_for_run(run, actuator, kind, window=(max(w.t_start, lead), w.t_end))
        for w in windows
    }


def _part_rows(
    exp: str, runs: Sequence[ExperimentRun], ctrls: Sequence[str], parts: Sequence[str]
) -> list[list[str]]:
    """Rows for each of `parts` of the runs (see `part_metrics`): its RMS error, and for
    steps its settled RMS, per controller."""
    if not parts:
        return []
    kind = "steps" if exp == "steps" else "tracking"
    figs = {e.controller.lower(): part_metrics(e.run, e.actuator, kind) for e in runs}
    rows = []
    for part in parts:
        for key in ("rms", "settled_rms") if kind == "steps" else ("rms",):
            vals = [
                fmt(key, figs[c][part][key]) if part in figs.get(c, {}) else DASH for c in ctrls
            ]
            thesis = _THESIS_TEXT.get(f"{exp}.{part}.{key}", DASH)
            here = {c: f[part] for c, f in figs.items() if part in f}
            rows.append(
                _with_ratio([label(key, f"{exp}, {part}"), thesis, *vals], key, here, ctrls)
            )
    return rows


def floor_rows(run: RunData, floor: RunData | None, kind: str | None = None) -> list[list[str]]:
    """The tracking figures of a closed-loop `run` (`TRACKING_KEYS`, also per part for a run
    in parts) as `[label, value, floor, value / floor]`, the floor from the oracle's `floor`
    run on the same wire and scenario (n/a when None): what `smactl sim` prints."""
    kind = kind or infer_kind(run)

    def figures(r: RunData | None) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        return (metrics_for_run(r, kind=kind), part_metrics(r, kind=kind)) if r else ({}, {})

    (mine, parts), (base, floor_parts) = figures(run), figures(floor)
    rows = []
    for key in TRACKING_KEYS:
        if key in mine:
            f = base.get(key, math.nan)
            rows.append([label(key), fmt(key, mine[key]), fmt(key, f), ratio_text(mine[key], f)])
    for part, m in parts.items():
        v, f = m["rms"], floor_parts.get(part, {}).get("rms", math.nan)
        rows.append([label("rms", part), fmt("rms", v), fmt("rms", f), ratio_text(v, f)])
    return rows


# -- drawing ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReportFigure:
    """A PNG written beside the report and its caption."""

    path: Path
    caption: str


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9.]+", "-", text.lower()).strip("-") or "part"


def run_figures(
    run: RunData,
    out_dir: PathLike,
    stem: str,
    actuator: str | None = None,
    title: str = "",
    loop_timing: bool = False,
) -> list[ReportFigure]:
    """The closed-loop figures of one run (tracking, error, current, hysteresis, and the loop
    lateness if asked and logged), as `STEM-*.png` in `out_dir`."""
    from smactl.experiments import plots  # the `plots` extra (matplotlib)

    a, title = run.actuator(actuator), title or stem
    ref, name = _reference(a), a.reference_key().replace("_", " ")

    def png(part: str) -> Path:
        return Path(out_dir) / f"{stem}-{part}.png"

    sp, meas = a.state["setpoint"], a.state["strain"] if name == "strain true" else None
    with np.errstate(invalid="ignore"):
        err = {f"{name} - reference": ref - sp}
    temp, pred = a.state["temperature_c"], a.state["strain_pred"]
    figs = [
        (
            plots.tracking(
                a.t, sp, ref, meas, out=png("tracking"), title=f"{title}: tracking", true_label=name
            ),
            "reference and strain",
        ),
        (
            plots.error(a.t, err, out=png("error"), title=f"{title}: tracking error"),
            "tracking error",
        ),
        (
            plots.current(
                a.t,
                a.control["command_a"],
                measured_a=a.state["current_a"],
                out=png("current"),
                title=f"{title}: current",
            ),
            "commanded and measured current",
        ),
        (
            plots.hysteresis(
                temp,
                ref,
                pred,
                out=png("hysteresis"),
                label=name,
                title=f"{title}: strain against estimated temperature",
                temperature_label="estimated temperature (C)",
            ),
            "strain-temperature hysteresis with the ANPM prediction",
        ),
    ]
    lp = run.loop
    if loop_timing and np.isfinite(lp["lateness_us"]).any():
        figs.append(
            (
                plots.lateness(
                    lp["t"],
                    lp["lateness_us"],
                    lp["overrun"],
                    out=png("lateness"),
                    title=f"{title}: loop lateness",
                ),
                "loop lateness and overruns",
            )
        )
    return [ReportFigure(path, f"{title}: {caption}") for path, caption in figs]


def _md_figures(figs: Sequence[ReportFigure]) -> str:
    return "\n\n".join(f"![{f.caption}]({f.path.name})" for f in figs)


def _identification_md(s: IdentificationSection, d: Path) -> str:
    from smactl.experiments import plots  # the `plots` extra (matplotlib)

    model = s.model if s.model is not None else model_from_run(s.run)
    a = s.run.actuator(s.actuator)
    temps = _fit_temperatures(s.run, a)
    curves = for_curves_from_run(s.run, s.actuator, model, temps)
    figs = [
        ReportFigure(
            plots.for_curves(
                [(c.kind, c.temperature_c, c.strain, c.fitted) for c in curves],
                out=d / "identification-for-curves.png",
            ),
            "Measured FOR curves and their networks (thesis Fig 2.11)",
        ),
        ReportFigure(
            plots.hysteresis(
                temps,
                a.state["strain"],
                out=d / "identification-hysteresis.png",
                title="Identification run: strain against temperature",
                temperature_label="estimated temperature (C)",
            ),
            "The identification run's reversal curves in the strain-temperature plane",
        ),
    ]
    m = metrics_for_run(s.run, s.actuator, "identification")
    rows = [
        [label(k), fmt(k, m[k])]
        for k in ("curves", "fit_rms_mean", "fit_rms_max", "fit_rms_true_mean", "duration_s")
    ]
    note = "" if model is not None else "\n\nNo model file attached to the log: no fits shown."
    return (
        "## Identification\n\n"
        + _table(["figure", "value"], rows)
        + note
        + "\n\n"
        + _md_figures(figs)
    )


def _prediction_window_figure(p: ActuatorData, w: Window, d: Path) -> ReportFigure:
    from smactl.experiments import plots  # the `plots` extra (matplotlib)

    key = p.reference_key()
    path = plots.prediction(
        p.t,
        _reference(p),
        p.state["strain_pred_offline"],
        p.state["strain_pred"],
        out=d / f"open-loop-{_slug(w.label)}-prediction.png",
        title=f"Open loop, {w.label}: NPM and ANPM predictions",
        measured_label=key.replace("_", " "),
    )
    caption = f"{w.label}: NPM (open loop) and ANPM (one step ahead) against {key}"
    return ReportFigure(path, caption + " (thesis Figs 2.13, 2.14)")


def _prediction_run_figures(a: ActuatorData, d: Path) -> list[ReportFigure]:
    from smactl.experiments import plots  # the `plots` extra (matplotlib)

    cur = plots.current(
        a.t,
        a.control["command_a"],
        measured_a=a.state["current_a"],
        out=d / "open-loop-current.png",
        title="Open loop: input current",
    )
    hyst = plots.hysteresis(
        a.state["temperature_c"],
        _reference(a),
        a.state["strain_pred"],
        out=d / "open-loop-hysteresis.png",
        temperature_label="estimated temperature (C)",
        label=a.reference_key().replace("_", " "),
    )
    return [
        ReportFigure(cur, "The random input current (thesis Fig 2.12)"),
        ReportFigure(hyst, "ANPM prediction against temperature (thesis Fig 2.15)"),
    ]


def _prediction_md(s: PredictionSection, d: Path) -> str:
    a = s.run.actuator(s.actuator)
    rows, figs = [], []
    for w in s.parts():
        p = a.window(w.t_start, w.t_end)
        m = prediction_figures(p)
        rows.append([w.label, *(fmt(k, m[k]) for k in _PRED_KEYS), fmt("samples", len(p))])
        figs.append(_prediction_window_figure(p, w, d))
    figs += _prediction_run_figures(a, d)
    header = [
        "part",
        "NPM RMS",
        "NPM max",
        "ANPM RMS",
        "ANPM max",
        "ANPM + bias RMS",
        "ANPM RMS vs measured",
        "floor vs measured",
        "periods",
    ]
    intro = (
        f"## Open-loop prediction\n\nErrors in strain, against `{a.reference_key()}`; the last "
        "two against the measured strain (the thesis's comparison): the ANPM's, and the floor "
        "of any one-step prediction there, the sensor's own noise."
    )
    return f"{intro}\n\n{_table(header, rows)}\n\n{_md_figures(figs)}"


#: One run's figures to draw: (run, out_dir, stem, actuator, title, loop_timing).
_FigureJob = tuple[RunData, Path, str, str | None, str, bool]


def _figure_job(e: ExperimentRun, d: Path, timing: bool) -> _FigureJob:
    title = f"{e.experiment}, {_COLUMN.get(e.controller.lower(), e.controller)}"
    return e.run, d, f"{_slug(e.experiment)}--{_slug(e.controller)}", e.actuator, title, timing


def _draw(job: _FigureJob) -> list[ReportFigure]:
    run, d, stem, actuator, title, timing = job
    return run_figures(run, d, stem, actuator, title, loop_timing=timing)


def _experiment_md(
    name: str, runs: Sequence[ExperimentRun], figures: Sequence[list[ReportFigure]]
) -> str:
    ctrls = [e.controller.lower() for e in runs]
    metrics = [_experiment_metrics(e) for e in runs]
    keys = [k for k in _FORMATS if k in metrics[0] and k not in ("curves",)]
    by_ctrl = dict(zip(ctrls, metrics, strict=True))
    rows = [
        _with_ratio([label(k), *(fmt(k, m[k]) for m in metrics)], k, by_ctrl, ctrls) for k in keys
    ]
    header = ["figure", *(_COLUMN.get(c, c) for c in ctrls)]
    header += [RATIO_COLUMN] if ORACLE in ctrls else []
    parts = [f"## {name}\n\n" + _table(header, rows)]
    for e, figs in zip(runs, figures, strict=True):
        title = f"{name}, {_COLUMN.get(e.controller.lower(), e.controller)}"
        parts.append(f"### {title}\n\n" + _md_figures(figs))
    return "\n\n".join(parts)


def _logs_md(sections: ReportSections) -> str:
    runs: list[tuple[str, RunData]] = []
    if sections.identification:
        runs.append(("identification", sections.identification.run))
    if sections.prediction:
        runs.append(("open-loop prediction", sections.prediction.run))
    runs += [(f"{e.experiment} / {e.controller}", e.run) for e in sections.experiments]
    rows = [
        [
            what,
            f"`{Path(r.source).name}`",
            "yes" if r.recovered.complete else "**no**",
            str(r.recovered.messages),
        ]
        for what, r in runs
    ]
    cut = [r.recovered.message for _, r in runs if not r.recovered.complete]
    text = "## Logs\n\n" + _table(["part", "log", "complete", "messages"], rows)
    return text + "".join(f"\n\n> {m}" for m in cut)


def write_report(out_dir: PathLike, sections: ReportSections, workers: int = 1) -> Path:
    """Writes `report.md`, its PNGs and `report.html` (the same, self-contained: `html`) into
    `out_dir` (created); returns the Markdown report's path.
    `workers` > 1 draws the closed-loop runs' figures in that many processes (spawned: a
    script calling this needs the `if __name__ == "__main__"` guard)."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    header, rows = summary_rows(sections)
    parts = [
        f"# {sections.title}",
        sections.intro,
        "## Summary\n\nsmactl's numbers are computed from the logs, against the true strain "
        "of the simulated plant when logged (else the measured strain); the thesis's were "
        "measured on its bench (Srivastava 2016). [model] rows are the NPM/ANPM "
        "predictions of the open-loop run (in `smactl demo`'s, on the thermal model's "
        "temperature estimate alone, with no correction from the measured strain); the "
        "ANPM's are one step ahead, made "
        "before the sample they predict is used to adapt. The thesis compared its ANPM output "
        "with its measured strain; scored that way here, no prediction can go below the "
        "floor row, the measured strain's own error (the sensor's noise at the predicted "
        "sample is not known when the prediction is made)."
        + (_ORACLE_NOTE if "oracle" in _controllers(sections.experiments) else "")
        + "\n\n"
        + _table(header, rows),
        *sections.extra_md,
    ]
    if sections.identification:
        parts.append(_identification_md(sections.identification, d))
    if sections.prediction:
        parts.append(_prediction_md(sections.prediction, d))
    by_exp: dict[str, list[ExperimentRun]] = {}
    for e in sections.experiments:
        by_exp.setdefault(e.experiment, []).append(e)
    order = _experiment_order(sections.experiments)
    jobs = [_figure_job(e, d, sections.loop_timing) for name in order for e in by_exp[name]]
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            drawn = iter(list(pool.map(_draw, jobs)))
    else:
        drawn = iter([_draw(job) for job in jobs])
    for name in order:
        parts.append(_experiment_md(name, by_exp[name], [next(drawn) for _ in by_exp[name]]))
    parts.append(_logs_md(sections))
    parts += [f"> {n}" for n in sections.notes]
    path = d / "report.md"
    path.write_text("\n\n".join(p for p in parts if p) + "\n", encoding="utf-8")
    from smactl.experiments.html import write_html  # the `plots` extra (markdown-it-py)

    write_html(path)
    return path


# -- JSON for replay -------------------------------------------------------------------------


def _jsonable(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer | np.bool_):
        return x.item()
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def loop_figures(run: RunData) -> dict[str, float]:
    """Loop timing: periods, overruns, lateness median/p99/max, step time mean/max (us)."""
    lp = run.loop
    late = lp["lateness_us"][np.isfinite(lp["lateness_us"])]
    step = lp["step_us"][np.isfinite(lp["step_us"])]
    nan = math.nan

    def pct(x: Array, q: float) -> float:
        return float(np.percentile(x, q)) if len(x) else nan

    return {
        "periods": float(len(lp["t"])),
        "overruns": float(np.count_nonzero(lp["overrun"])),
        "lateness_us_p50": pct(late, 50),
        "lateness_us_p99": pct(late, 99),
        "lateness_us_max": float(late.max()) if len(late) else nan,
        "step_us_mean": float(step.mean()) if len(step) else nan,
        "step_us_max": float(step.max()) if len(step) else nan,
    }


def figures_json(run: RunData) -> dict[str, Any]:
    """Everything `smactl replay --json` prints about one log: how it was read, its metadata,
    per actuator the kind, the reference and the figures of merit, loop timing, and event and
    command counts. JSON-ready (non-finite numbers as None)."""
    actuators = {}
    for name, a in run.actuators.items():
        kind = infer_kind(run, name)
        actuators[name] = {
            "kind": kind,
            "reference": a.reference_key(),
            "figures": metrics_for_run(run, name, kind),
        }
    levels = Counter(str(e.get("level")) for e in run.events)
    codes = Counter(str(e.get("code")) for e in run.events)
    summary: dict[str, Any] = _jsonable(
        {
            "source": run.source,
            "experiment": run.experiment,
            "run": run.run_info,
            "recovered": asdict(run.recovered),
            "attachments": run.attachment_names,
            "actuators": actuators,
            "loop": loop_figures(run),
            "events": {"total": len(run.events), "by_level": dict(levels), "by_code": dict(codes)},
            "commands": {
                "total": len(run.commands),
                "refused": sum(1 for c in run.commands if c.get("accepted") is False),
            },
        }
    )
    return summary
