"""The simulated calibration and validation campaign of a sensorized shaft: writes one MCAP log
per experiment (`EXPERIMENT--none.mcap`), calibrates from the logs as `smactl sensor calibrate`
would, judges every experiment from its log, and writes the figures, the metrics and a report
section beside the thesis's numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from smactl.daq.shaft import (
    Campaign,
    Loads,
    ShaftParams,
    ShaftSimulator,
    StretchParams,
    TipOrientation,
    hung_weights,
    no_load,
    random_hand,
    stretch_test,
)
from smactl.sensing import pipeline, report
from smactl.sensing.files import CalibrationFile, jsonable
from smactl.sensing.logs import SensingLogWriter, read_log


def record(
    sim: ShaftSimulator,
    loads: Loads,
    path: Path,
    experiment: str,
    sensor_id: str = "shaft",
    calibration: CalibrationFile | None = None,
    reference: str = "applied",
    force_topic: bool = True,
) -> Path:
    """Runs `loads` on `sim` and logs the raw topic (and, with a calibration, the force topic
    the daemon's chain would publish). The log's time starts at 0 when the recording does.
    `reference`: `ft` logs the reference F/T sensor (mounted for calibration and validation),
    `applied` the known applied force (hung weights, no load), as the thesis compared them.
    `force_topic`: whether to log the chain's forces too (needs the calibration)."""
    p = sim.p
    t_start, t_on = sim.t, sim.t_on_s
    out = sim.advance(loads)
    t = out["t"] - t_start
    if reference not in ("ft", "applied"):
        raise ValueError(f"reference must be 'ft' or 'applied', got {reference!r}")
    ref = out["reference_n"] if reference == "ft" else loads.applied_n
    with SensingLogWriter(path, experiment, sensor_id, "sim", p.sample_hz, switch_on_t=-t_on) as w:
        w.attach("shaft.json", json.dumps(p.to_dict(), indent=2).encode())
        w.write_raw(
            t, out["volts"], ref, loads.phase, loads.orientation, loads.mass_kg, loads.settled
        )
        if calibration is not None:
            w.attach("calibration.json", calibration.to_json().encode())
        if calibration is not None and force_topic:
            state = None
            if calibration.drift is not None:
                tau = calibration.drift.tau_s
                first = float(t[0]) - p.dt_s + t_on
                state = (1 - math.exp(-first / tau[0]), 1 - math.exp(-first / tau[1]))
            forces, strains = calibration.chain(state).step_batch(out["volts"], p.dt_s)
            w.write_force(t, forces, strains, calibration.drift is not None)
    return path


def write_campaign(
    out_dir: str | Path,
    seed: int = 0,
    params: ShaftParams | None = None,
    campaign: Campaign | None = None,
    stretch: StretchParams | None = None,
    sensor_id: str = "shaft",
) -> dict[str, Any]:
    """Simulates the whole campaign and writes its logs and the calibration file; returns the
    paths: `gauge_factor`, `warmup` (list), `calibration`, `calibration_file`, `validation`,
    `orientations`, `resolution`, `drift_switch_on`, `drift_warm`."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p = params or ShaftParams()
    c = campaign or Campaign()
    fs = p.sample_hz
    paths: dict[str, Any] = {}

    st = stretch_test(stretch, seed)
    paths["gauge_factor"] = out / "sensing-gauge-factor--none.mcap"
    sp = stretch or StretchParams()
    with SensingLogWriter(
        paths["gauge_factor"], "sensing-gauge-factor", sensor_id, "sim", sp.sample_hz
    ) as w:
        w.write_stretch(st["t"], st["strain"], st["resistance_ohm"], st["cycle"])

    paths["warmup"] = []
    for k in range(c.warmup_fit_runs):
        sim = ShaftSimulator(p, seed=1000 * seed + 100 + k, t_on_s=0.0)
        path = out / f"sensing-warmup-{k + 1}--none.mcap"
        record(sim, no_load(c.warmup_fit_s, fs), path, "sensing-warmup", sensor_id)
        paths["warmup"].append(path)

    # One warm session: calibration, then the assessment, as on the bench.
    rng = np.random.default_rng(1000 * seed + 1)
    session = ShaftSimulator(p, seed=1000 * seed + 2, t_on_s=c.warm_s)
    paths["calibration"] = record(
        session,
        Loads.concat([no_load(c.no_load_s, fs), random_hand(c.calibration_s, rng, fs)]),
        out / "sensing-calibration--none.mcap",
        "sensing-calibration",
        sensor_id,
        reference="ft",
    )
    sections = {"ei_n_m2": p.ei_n_m2, "radius_m": p.radius_m, "l_y_m": p.l_y_m}
    cal, _ = pipeline.calibrate_from_log(
        paths["calibration"], sensor_id, p.bridge(), paths["warmup"], sections=sections
    )
    paths["calibration_file"] = out / "sensing-calibration.json"
    cal.save(paths["calibration_file"])
    paths["validation"] = record(
        session,
        random_hand(c.validation_s, rng, fs),
        out / "sensing-validation--none.mcap",
        "sensing-validation",
        sensor_id,
        cal,
        reference="ft",
    )
    paths["orientations"] = record(
        session,
        Loads.concat(
            [
                no_load(2.0, fs),
                hung_weights(
                    c.orientation_masses_kg, c.orientations, fs, c.step_s, c.settle_s, rng=rng
                ),
            ]
        ),
        out / "sensing-orientations--none.mcap",
        "sensing-orientations",
        sensor_id,
        cal,
    )
    paths["resolution"] = record(
        session,
        Loads.concat(
            [
                no_load(2.0, fs),
                hung_weights(
                    c.resolution_masses_kg,
                    [TipOrientation(-90.0, 0.0)],
                    fs,
                    c.step_s,
                    c.settle_s,
                    rng=rng,
                ),
            ]
        ),
        out / "sensing-resolution--none.mcap",
        "sensing-resolution",
        sensor_id,
        cal,
    )
    paths["drift_switch_on"] = record(
        ShaftSimulator(p, seed=1000 * seed + 3, t_on_s=0.0),
        no_load(c.drift_s, fs),
        out / "sensing-drift-switch-on--none.mcap",
        "sensing-drift-switch-on",
        sensor_id,
        cal,
        force_topic=False,
    )
    paths["drift_warm"] = record(
        ShaftSimulator(p, seed=1000 * seed + 4, t_on_s=c.warm_s),
        no_load(c.drift_s, fs),
        out / "sensing-drift-warm--none.mcap",
        "sensing-drift-warm",
        sensor_id,
        cal,
        force_topic=False,
    )
    return paths


def analyse_campaign(paths: dict[str, Any], calibration: CalibrationFile) -> dict[str, Any]:
    """Every experiment's metrics from its log (with the arrays for the figures)."""
    results: dict[str, Any] = {}
    for key in (
        "gauge_factor",
        "calibration",
        "validation",
        "orientations",
        "resolution",
        "drift_switch_on",
        "drift_warm",
    ):
        results[key] = pipeline.analyse(read_log(paths[key]), calibration)
    return results


def run_sensing_demo(
    out_dir: str | Path,
    seed: int = 0,
    params: ShaftParams | None = None,
    campaign: Campaign | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Runs the simulated campaign into `out_dir`: the logs, `sensing-calibration.json`, the
    figures `sensing-*.png`, `sensing-metrics.json` and `sensing-report.md`. Returns the
    metrics: `summary` (headline numbers, THESIS's keys), `thesis`, per-experiment results
    (without arrays), `figures` and `logs`."""
    out = Path(out_dir)
    paths = write_campaign(out, seed, params, campaign)
    from smactl.sensing.files import load_calibration

    cal = load_calibration(paths["calibration_file"])
    results = analyse_campaign(paths, cal)
    figs = report.figures(results, out) if figures else {}
    summary = report.summary(results)
    metrics: dict[str, Any] = {
        "summary": summary,
        "thesis": report.THESIS,
        "experiments": {k: pipeline.strip_series(v) for k, v in results.items()},
        "figures": figs,
        "logs": {
            k: [str(x) for x in v] if isinstance(v, list) else str(v) for k, v in paths.items()
        },
    }
    (out / "sensing-metrics.json").write_text(
        json.dumps(jsonable(metrics, nonfinite_to_none=False), indent=2, allow_nan=True) + "\n"
    )
    (out / "sensing-report.md").write_text(report.markdown(summary, figs))
    return metrics
