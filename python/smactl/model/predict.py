"""Predictions of a recorded run by a model (`smactl predict MODEL LOG`): the open-loop model,
the adaptive model's one-step prediction (with its output correction) and its N-step
prediction (N the MPC's horizon `mpc.n2`), over the recorded input, beside the persistence
predictor (next strain = last measured), which any one-step prediction has to beat.

The per-step numerics are the core's (`smactl._core.predict_record`, `smactl_core::predict`);
here: reading the log, the settings, the figures and the output log.

The log is any smactl log with `/sma/ID/state` (a run, an identification, an imported record):
the strain from `strain`, the input commanded each period in the model's input unit
(`command_a` of `/sma/ID/control`, or of the state topic in identification logs, or an imported
record's `input` when its input kind is the model's), the resistance and the validity where
logged. Errors (`PredictError`) name the file and what it lacks.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.config.settings import merged_patch
from smactl.mcaplog import LogAttachment, run_metadata
from smactl.mcaplog.sink import McapSink
from smactl.model.files import identified_range
from smactl.model.identify.records import KINDS, supply_scale
from smactl.runlog import ActuatorData, RunData

Array = np.ndarray

#: The settings `predict` lays over the controller's preset (under the caller's patch): the
#: trend output correction and the lost-model test on (docs/mpc.md, "Predicting a record"),
#: and no clamp on the correction within the valid strain range (the controller's 0.01 held a
#: 3-level model's N-step prediction 1.5e-2 off on its own identification run: 3.1e-3 RMS).
PREDICT_PATCH: dict[str, Any] = {
    "correction": {"mode": "trend", "lost_window": 300},
    "bias_max": 0.2,
}

#: The output topic (one message per period) and its schema.
TOPIC = "/predict/{}"
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "smactl.Prediction",
    "description": "One period of a recorded run and its predictions (smactl predict); "
    "every prediction of the period's strain was made before it was measured.",
    "type": "object",
    "properties": {
        key: {"type": "number", "description": text}
        for key, text in (
            ("t", "seconds since the run began"),
            ("strain", "measured strain (left out if invalid)"),
            ("strain_true", "a simulated wire's true strain"),
            ("command_a", "current commanded at t, A"),
            ("open_loop", "open-loop model (offline NPM)"),
            ("model", "adaptive model, no output correction"),
            ("one_step", "adaptive one-step, with correction"),
            ("n_step", "adaptive, made N periods before"),
            ("persistence", "the strain measured one before"),
            ("temperature_c", "temperature estimate, C"),
        )
    },
    "required": ["t", "command_a"],
    "additionalProperties": False,
}
#: Predictors in the order they are reported.
PREDICTORS = ("open_loop", "one_step", "n_step", "persistence")


class PredictError(ValueError):
    """A log or model that cannot be predicted; the message names the file and what is wrong."""


@dataclass
class Prediction:
    """The predictions of one actuator of a log, one element per period, and their figures."""

    source: str
    actuator: str
    n: int
    t: Array
    strain: Array
    reference: Array
    reference_key: str
    command_a: Array
    series: dict[str, Array]
    temperature_c: Array
    lost_t: list[float]
    unit: tuple[str, float] | None = None
    settings: dict[str, Any] = field(default_factory=dict)

    def figures(self) -> dict[str, dict[str, float]]:
        """RMS and max error of each predictor against the reference (the true strain of a
        simulated wire, else the measured strain), over the periods all of them predict."""
        ok = np.isfinite(self.reference)
        for v in self.series.values():
            ok &= np.isfinite(v)
        out = {}
        for name in PREDICTORS:
            e = self.series[name][ok] - self.reference[ok]
            rms = float(np.sqrt(np.mean(e**2))) if len(e) else math.nan
            mx = float(np.max(np.abs(e))) if len(e) else math.nan
            out[name] = {"rms": rms, "max": mx}
        return out

    def has_motion(self) -> bool:
        """Whether the wire moved (its reference spans more than ten times the RMS step of the
        persistence predictor): a record without motion says nothing about prediction."""
        ok = np.isfinite(self.reference)
        if ok.sum() < 3:
            return False
        span = float(np.ptp(self.reference[ok]))
        step = self.figures()["persistence"]["rms"]
        return bool(span > 10 * step)


def _command(a: ActuatorData, path: str, run: RunData, model: _core.Model) -> Array:
    """The input commanded each period, in the model's input unit: `command_a` (a run's command
    in its actuator's unit), else an imported record's `input` when the record's input kind is
    the model's (a duty for a PWM model, ...)."""
    for cols in (a.control, a.state):
        u = cols.get("command_a")
        if u is not None and np.any(np.isfinite(u)):
            return np.asarray(u, dtype=float)
    kind, want = run.run_info.get("input_kind"), model.thermal.input
    u = a.state.get("input")
    if u is not None and np.any(np.isfinite(u)) and KINDS.get(kind or "") == want:
        scale = supply_scale(a, run.run_info)  # a logged PWM supply: the model's supply's duty
        return np.asarray(np.asarray(u, dtype=float) * (1.0 if scale is None else scale))
    hint = (
        f" (it logs a {kind} input, the model is driven by {want}: identify a model in the "
        "record's input kind)"
        if u is not None and kind is not None and kind != want
        else ""
    )
    raise PredictError(
        f"{path}: no recorded command in the model's input ({want}: command_a on "
        f"/sma/ID/control or /sma/ID/state, or an imported record's input){hint}; its state "
        f"has {sorted(k for k, v in a.state.items() if _logged(v))}"
    )


def _flag(x: Any) -> float:
    """A logged `valid` as 1 / 0, nan where not logged."""
    if x is None or isinstance(x, str):
        return math.nan
    v = float(x)
    return v if math.isfinite(v) else math.nan


def _logged(v: Array) -> bool:
    return (v.dtype.kind in "fc" and bool(np.any(np.isfinite(v)))) or v.dtype.kind not in "fc"


def _unit(run: RunData, a: ActuatorData) -> tuple[str, float] | None:
    """The sensor's own unit and its size in strain: `output_raw` (an imported record's sensor
    value) against the strain it was converted to, fitted `strain = a raw + b` on the record
    (the conversion is linear; its offset moves per record with the re-zeroing); None when the
    log has no raw output or it does not determine the scale."""
    raw = a.state.get("output_raw")
    if raw is None:
        return None
    y = a.state["strain"]
    ok = np.isfinite(raw) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(raw[ok]) == 0:
        return None
    slope = float(np.polyfit(raw[ok], y[ok], 1)[0])
    if not (math.isfinite(slope) and slope != 0):
        return None
    unit = run.run_info.get("output_unit", "sensor unit")
    return unit, abs(slope)


def settings_json(model: _core.Model, patch: str | Mapping[str, Any] | None) -> str:
    """The controller settings predict runs: the default preset, the current range the model
    was identified over, `PREDICT_PATCH`, then `patch` (validated by the core)."""
    rng = identified_range(model)
    base: dict[str, Any] = {"u_min_a": rng[0], "u_max_a": rng[1]} if rng else {}
    merged = merged_patch(base, PREDICT_PATCH, patch or {})
    return _core.controller_settings("default", merged)


def predict(
    model: _core.Model,
    log: str | os.PathLike[str] | RunData,
    actuator: str | None = None,
    patch: str | Mapping[str, Any] | None = None,
    n: int | None = None,
) -> Prediction:
    """The predictions of `actuator` (default: the log's only one) of `log` by `model`; `n`
    (default: the settings' `mpc.n2`) is the N-step horizon in periods."""
    run = log if isinstance(log, RunData) else RunData.read_as(log, PredictError)
    path = run.source
    if not run.actuators:
        topics = sorted(run.other)
        raise PredictError(
            f"{path}: no /sma/ID/state topic (not a smactl run log); it has {topics}"
        )
    try:
        a = run.actuator(actuator)
    except ValueError as e:
        raise PredictError(str(e)) from None
    name = actuator or next(iter(run.actuators))
    strain = np.asarray(a.state["strain"], dtype=float)
    if not np.any(np.isfinite(strain)):
        raise PredictError(f"{path}: actuator {name!r} has no measured strain")
    command = _command(a, path, run, model)
    try:
        text = settings_json(model, patch)
    except ValueError as e:
        raise PredictError(f"settings: {e}") from None
    settings = json.loads(text)
    horizon = int(n if n is not None else settings["mpc"]["n2"])
    ok = np.isfinite(strain)
    flags = np.array([_flag(x) for x in a.state.get("valid", [])], dtype=float)
    valid_b = ok if not np.any(np.isfinite(flags)) else (flags == 1) & ok
    try:
        out = _core.predict_record(
            model.to_json(),
            strain,
            np.asarray(a.state["resistance_ohm"], dtype=float),
            np.ascontiguousarray(valid_b, dtype=bool),
            command,
            horizon,
            text,
        )
    except ValueError as e:
        raise PredictError(f"{path}: {e}") from None
    series = {k: np.asarray(out[k], dtype=float) for k in ("open_loop", "one_step", "n_step")}
    series["persistence"] = np.concatenate([[math.nan], np.where(valid_b, strain, math.nan)[:-1]])
    series["model"] = np.asarray(out["model"], dtype=float)
    ref_key = a.reference_key()
    t = np.asarray(a.t, dtype=float)
    return Prediction(
        source=path,
        actuator=name,
        n=horizon,
        t=t,
        strain=strain,
        reference=np.asarray(a.state[ref_key], dtype=float),
        reference_key=ref_key,
        command_a=command,
        series=series,
        temperature_c=np.asarray(out["temperature_c"], dtype=float),
        lost_t=[float(x) for x in t[np.asarray(out["lost"], dtype=bool)]],
        unit=_unit(run, a),
        settings=settings,
    )


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def write_log(p: Prediction, model: _core.Model, path: str | os.PathLike[str]) -> Path:
    """The predictions as an MCAP log at `path` (refused if it exists): `run` metadata
    (experiment `predict`, the source log, the horizon), `/predict/ID` per period, an
    `/events` warning `model_lost` where the lost-model test reset the adapted model, and the
    model and settings attached."""
    out = Path(path)
    if out.exists():
        raise PredictError(f"{out}: exists (remove it or choose another --out)")
    meta = run_metadata(
        "predict", experiment="predict", actuator=p.actuator, source=p.source, horizon=p.n
    )
    attachments = [
        LogAttachment("model.json", model.to_json().encode(), "application/json"),
        LogAttachment("controller.json", json.dumps(p.settings).encode(), "application/json"),
    ]
    topic = TOPIC.format(p.actuator)
    sink = McapSink.offline(out, meta, attachments, topic, SCHEMA)
    try:
        true = p.reference if p.reference_key == "strain_true" else None
        for k in range(len(p.t)):
            msg: dict[str, Any] = {"t": float(p.t[k]), "command_a": float(p.command_a[k])}
            values = {"strain": p.strain[k], "temperature_c": p.temperature_c[k]}
            values.update({name: v[k] for name, v in p.series.items()})
            if true is not None:
                values["strain_true"] = true[k]
            msg.update({key: float(v) for key, v in values.items() if math.isfinite(v)})
            if not math.isfinite(msg["t"]) or not math.isfinite(msg["command_a"]):
                continue
            sink.write(topic, msg)
        for t in p.lost_t:
            sink.write(
                "/events",
                {
                    "t": t,
                    "level": "warning",
                    "code": "model_lost",
                    "message": "adapted model lost (one-step error far above the open-loop "
                    "model's): reset to the offline NPM",
                    "actuator": p.actuator,
                },
            )
        sink.finish()
    finally:
        sink.close()
    return out


def _fmt_unit(p: Prediction, strain: float) -> str:
    if p.unit is None or not math.isfinite(strain):
        return ""
    unit, per = p.unit
    return f"  {strain / per:.4g} {unit}"


def summary(p: Prediction) -> str:
    """The figures as lines of text: RMS and max error per predictor (in the sensor's unit
    too when the log says how), and the one-step and N-step against their references."""
    f = p.figures()
    labels = {
        "open_loop": "open-loop model",
        "one_step": "adaptive, one step",
        "n_step": f"adaptive, {p.n} steps (MPC horizon)",
        "persistence": "persistence (last measured)",
    }
    lines = [f"{p.source}: {p.actuator}, {len(p.t)} periods, against {p.reference_key}"]
    for name in PREDICTORS:
        rms, mx = f[name]["rms"], f[name]["max"]
        rms_s, max_s = f"{rms:.3e}{_fmt_unit(p, rms)}", f"{mx:.3e}{_fmt_unit(p, mx)}"
        lines.append(f"  {labels[name]:38s} RMS {rms_s}   max {max_s}")
    pers = f["persistence"]["rms"]
    lines.append(
        f"  one-step / persistence {f['one_step']['rms'] / pers:.2f}, one-step / open loop "
        f"{f['one_step']['rms'] / f['open_loop']['rms']:.3f}, {p.n}-step / open loop "
        f"{f['n_step']['rms'] / f['open_loop']['rms']:.3f}"
    )
    if not p.has_motion():
        lines.append("  (the wire hardly moves in this record: the ratios say little)")
    if p.lost_t:
        times = ", ".join(f"{t:.1f}" for t in p.lost_t[:10])
        lines.append(f"  the adapted model was found lost and reset at t = {times} s")
    return "\n".join(lines)
