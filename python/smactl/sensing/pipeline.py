"""From logs to results: the gauge factor, the calibration file and each experiment's metrics.

These are what the CLI (`smactl sensor ...`) and the demo call; they read MCAP logs written as
`smactl.sensing.logs` describes and return plain dicts (JSON-able) and `CalibrationFile`s.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import smactl
from smactl import _core
from smactl.sensing import calibrate as cb
from smactl.sensing.files import CalibrationFile, DriftSpec
from smactl.sensing.logs import LogError, SensingLog, read_log

#: Experiment names of the simulated campaign (the `experiment` of a log's `run` metadata).
EXPERIMENTS = (
    "sensing-gauge-factor",
    "sensing-warmup",
    "sensing-calibration",
    "sensing-validation",
    "sensing-orientations",
    "sensing-resolution",
    "sensing-drift-switch-on",
    "sensing-drift-warm",
)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def gauge_factor_from_log(log: SensingLog) -> cb.GaugeFactorFit:
    """The gauge factor fit (3.3) of a log's `/sensor/ID/stretch` topic."""
    s = log.require("stretch")
    return cb.fit_gauge_factor(s["strain"], s["resistance_ohm"], s["cycle"])


def fit_warmup(paths: Sequence[str | Path], sensor_id: str | None = None) -> cb.DriftFit:
    """The warm-up drift model from no-load switch-on logs."""
    runs = []
    for p in paths:
        log = read_log(p, sensor_id)
        raw = log.require("raw")
        runs.append((raw["t"], raw["volts"], log.switch_on_t))
    return cb.fit_drift_model(runs)


def calibrate_from_log(
    path: str | Path,
    sensor_id: str | None = None,
    bridge: _core.BridgeParams | None = None,
    warmup: Sequence[str | Path] = (),
    holdout_fraction: float = 0.25,
    sections: dict[str, float] | None = None,
    lowpass_hz: float = 60.0,
) -> tuple[CalibrationFile, cb.CalibrationFit]:
    """Fits T from a calibration log: the samples of phase `no-load` give the offsets and the
    noise, every other sample with a reference force is fitted (the last `holdout_fraction`
    held back). The reference goes through the chain's RC low-pass (`lowpass_hz`, 0: not)
    before the fit, as the bridge voltages did. With `warmup` logs, the drift model is fitted
    too and the thermal state at the offsets taken from the calibration log's switch-on
    time."""
    path = Path(path)
    log = read_log(path, sensor_id)
    raw = log.require("raw")
    no_load = (raw["phase"] == "no-load") & raw["settled"]
    if no_load.sum() == 0:
        raise LogError(f"{path}: no samples of phase 'no-load' to take the offsets from")
    loaded = (raw["phase"] != "no-load") & np.isfinite(raw["reference_n"]).all(axis=1)
    filt = (lowpass_hz, 1.0 / log.sample_hz) if lowpass_hz > 0 else None
    fit = cb.fit_calibration(
        raw["volts"],
        raw["reference_n"],
        no_load,
        loaded,
        holdout_fraction,
        reference_filter=filt,
    )
    bridge = bridge or _core.BridgeParams.thesis()
    drift = None
    drift_fit = None
    if warmup:
        drift_fit = fit_warmup(warmup, log.sensor_id)
        t_on = float(raw["t"][no_load].mean()) - log.switch_on_t
        tau = drift_fit.tau_s
        at = (1 - math.exp(-max(t_on, 0) / tau[0]), 1 - math.exp(-max(t_on, 0) / tau[1]))
        drift = DriftSpec(tau, drift_fit.gains_v, at)
    stats = fit.stats()
    if drift_fit is not None:
        stats["drift"] = {
            "residual_rms_v": drift_fit.residual_rms_v.tolist(),
            "n_windows": drift_fit.n_windows,
            "logs": [str(p) for p in warmup],
        }
    cal = CalibrationFile(
        sensor=log.sensor_id,
        bridges=[bridge] * 4,
        t=fit.t,
        offsets=fit.offsets,
        drift=drift,
        sections=sections,
        fit=stats,
        provenance={
            "log": str(path),
            "log_sha256": _sha256(path),
            "experiment": log.experiment,
            "created_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "smactl_version": smactl.__version__,
        },
    )
    return cal, fit


def true_t(log: SensingLog) -> np.ndarray | None:
    """The simulated shaft's true T from the log's `shaft.json` attachment (None otherwise)."""
    blob = log.attachments.get("shaft.json")
    if blob is None:
        return None
    return np.asarray(json.loads(blob)["true_t"], dtype=float)


def calibration_of(log: SensingLog, cal: CalibrationFile | None) -> CalibrationFile:
    """The calibration to judge a log by: the one given, else the log's attachment."""
    if cal is not None:
        return cal
    blob = log.calibration_attachment
    if blob is None:
        raise LogError(
            f"{log.path}: give a calibration (--calibration T.json); the log has none attached"
        )
    from smactl.sensing.files import loads_calibration

    return loads_calibration(blob.decode(), f"{log.path}:calibration")


def kind_of(log: SensingLog) -> str:
    """What a log is, from its `experiment` name, else from its content."""
    for name in EXPERIMENTS:
        if log.experiment.startswith(name):
            return name
    if log.stretch:
        return "sensing-gauge-factor"
    raw = log.require("raw")
    if log.from_daemon:
        # A daemon log: judged against its reference F/T sensor if it has one, else as drift.
        if np.isfinite(raw["reference_n"]).all(axis=1).any():
            return "sensing-validation"
        return (
            "sensing-drift-switch-on"
            if log.switch_on_t >= raw["t"][0] - 1
            else "sensing-drift-warm"
        )
    phases = set(raw["phase"].tolist())
    if "weights" in phases:
        n_or = len(set(raw["orientation"][raw["orientation"] >= 0].tolist()))
        return "sensing-orientations" if n_or > 1 else "sensing-resolution"
    if phases - {"no-load", ""}:
        return "sensing-validation"
    return "sensing-drift-switch-on" if log.switch_on_t >= raw["t"][0] - 1 else "sensing-drift-warm"


def analyse(log: SensingLog, cal: CalibrationFile | None = None) -> dict[str, Any]:
    """The metrics of one log, by its kind; the arrays for the figures are under `series`."""
    kind = kind_of(log)
    out: dict[str, Any] = {"kind": kind, "log": str(log.path), "experiment": log.experiment}
    if kind == "sensing-gauge-factor":
        g = gauge_factor_from_log(log)
        out.update(g.to_dict())
        s = log.stretch
        out["series"] = {"strain": s["strain"], "resistance_ohm": s["resistance_ohm"]}
        return out
    raw = log.require("raw")
    if kind == "sensing-calibration":
        _calf, fit = calibrate_from_log(log.path, log.sensor_id)
        out.update(fit.stats())
        out["t"] = fit.t.tolist()
        tt = true_t(log)
        if tt is not None:
            z, chi2 = cb.t_error_z(fit, tt)
            out["recovery"] = {
                "t_true": tt.tolist(),
                "t_error": (fit.t - tt).tolist(),
                "z": z.tolist(),
                "max_abs_z": float(np.abs(z).max()),
                "chi2_8dof": chi2,
                "bound_4se": (4 * fit.t_standard_error).tolist(),
                "within_4se": bool(np.abs(z).max() <= 4.0),
            }
        sel = raw["phase"] != "no-load"
        out["series"] = {
            "t": raw["t"][sel],
            "reference_n": raw["reference_n"][sel],
            "measured_n": fit.calibration().apply_batch(raw["volts"][sel]),
        }
        return out
    c = calibration_of(log, cal)
    core = c.calibration()
    if kind == "sensing-warmup":
        d = cb.drift(raw["t"], core.apply_batch(raw["volts"]))
        out.update({k: v for k, v in d.items() if not k.startswith("series")})
        return out
    if kind == "sensing-validation":
        sel = np.isfinite(raw["reference_n"]).all(axis=1) & (raw["phase"] != "no-load")
        # A daemon log is judged by the forces it published (drift compensated if it was).
        published = log.force["force_n"][sel] if log.from_daemon else None
        out.update(cb.force_errors(core, raw["volts"][sel], raw["reference_n"][sel], published))
        if log.from_daemon:
            out["drift_compensated"] = bool(log.force["drift_compensated"].all())
        out["series"] = {
            "t": raw["t"][sel],
            "reference_n": raw["reference_n"][sel],
            "measured_n": core.apply_batch(raw["volts"][sel]) if published is None else published,
        }
        if log.force:
            # The force the chain published against the same chain recomputed now.
            f = log.force["force_n"]
            chain = c.chain(_state_at(c, float(raw["t"][0]) - 1 / log.sample_hz - log.switch_on_t))
            again, _ = chain.step_batch(raw["volts"], 1 / log.sample_hz)
            out["published_vs_recomputed_max_n"] = float(np.nanmax(np.abs(f - again)))
        return out
    if kind == "sensing-orientations":
        out.update(
            cb.tip_errors(
                core, raw["volts"], raw["reference_n"], raw["orientation"], raw["settled"]
            )
        )
        out["series"] = {
            "t": raw["t"],
            "measured_n": core.apply_batch(raw["volts"]),
            "applied_n": raw["reference_n"],
            "orientation": raw["orientation"],
            "settled": raw["settled"],
        }
        return out
    if kind == "sensing-resolution":
        w = raw["phase"] == "weights"
        heavy = np.argmax(np.where(w, raw["mass_kg"], -1))
        a = raw["reference_n"][heavy]
        direction = a / max(float(np.hypot(*a)), 1e-300)
        out.update(
            cb.resolution(core, raw["volts"][w], raw["mass_kg"][w], raw["settled"][w], direction)
        )
        out["series"] = {
            "t": raw["t"],
            "measured_n": core.apply_batch(raw["volts"]),
            "applied_n": raw["reference_n"],
        }
        return out
    # Drift: uncompensated and, with a drift model, compensated.
    bridges = c.bridges
    f0, _ = cb.compensated_forces(core, bridges, None, raw["t"], raw["volts"], log.switch_on_t)
    d0 = cb.drift(raw["t"], f0)
    out["uncompensated"] = d0
    if c.drift is not None:
        f1, _ = cb.compensated_forces(
            core, bridges, c.drift.model(), raw["t"], raw["volts"], log.switch_on_t
        )
        d1 = cb.drift(raw["t"], f1)
        out["compensated"] = d1
        out["reduction_at_s"] = [
            abs(a) / max(abs(b), 1e-12) for a, b in zip(d0["drift_n"], d1["drift_n"], strict=True)
        ]
        out["reduction_max"] = [
            abs(a) / max(abs(b), 1e-12)
            for a, b in zip(d0["max_abs_drift_n"], d1["max_abs_drift_n"], strict=True)
        ]
    return out


def _state_at(c: CalibrationFile, t_on: float) -> tuple[float, float] | None:
    if c.drift is None:
        return None
    tau = c.drift.tau_s
    return (1 - math.exp(-max(t_on, 0) / tau[0]), 1 - math.exp(-max(t_on, 0) / tau[1]))


def strip_series(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics without the arrays kept for the figures (for JSON and the report)."""
    out = {}
    for k, v in metrics.items():
        if k in ("series", "series_t", "series_n"):
            continue
        out[k] = strip_series(v) if isinstance(v, dict) else v
    return out
