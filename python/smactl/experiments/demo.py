"""`smactl demo`: identify the simulated wire, run the thesis's experiments with the ANPMPC and
the PID baseline, calibrate the simulated sensorized shaft, and write the logs, the model and a
report whose every number is computed from the logs (SPEC section 9).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from smactl import _core, experiments
from smactl.daq.base import DaqBackend, describe
from smactl.daq.sim import PlantConfig
from smactl.experiments.report import (
    ExperimentRun,
    IdentificationSection,
    PredictionSection,
    ReportSections,
    write_report,
)
from smactl.model import identify, save_model
from smactl.progress import Phases as Progress
from smactl.runlog import RunData

#: The demo's wire: the sim backend's plant, or a factory of a simulated plugin backend.
Wire = PlantConfig | Callable[[], DaqBackend]


@dataclass
class DemoResult:
    """What the demo wrote, and how long each part took."""

    out_dir: Path
    report: Path
    model: Path
    logs: list[Path] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    sensing: dict[str, Any] = field(default_factory=dict)


#: The identification run's (experiment, controller), as its log is named.
IDENTIFICATION = ("identification", "none")


def wire_runs() -> list[tuple[str, str]]:
    """(experiment, controller) of every run on the wire after the identification, in order:
    each experiment with every controller and the oracle, the open-loop ones once."""
    runs = []
    for name in experiments.EXPERIMENTS:
        if name in experiments.OPEN_LOOP:
            runs.append((name, "none"))
        else:
            runs += [(name, c) for c in (*experiments.CONTROLLERS, experiments.ORACLE)]
    return runs


def wire_log_names() -> list[str]:
    """The file names of the wire's logs the demo writes into its folder (the identification
    first); the only files of the folder a second run removes."""
    runs = [IDENTIFICATION, *wire_runs()]
    return [experiments.log_name(name, ctrl) for name, ctrl in runs]


def _identify(
    out: Path, wire: Wire, seed: int, progress: Progress | None
) -> tuple[_core.Model, Path]:
    """The identification run over the wire's current range (`identify.current_range`),
    logged (the fitted model is attached to its log)."""
    path = out / experiments.log_name(*IDENTIFICATION)
    cb = (lambda d, n: progress("identification", d, n)) if progress else None
    if isinstance(wire, PlantConfig):
        result = identify.identify_simulated(
            wire, seed, actuator=experiments.ACTUATOR, log_path=path, progress=cb
        )
        return result.model, path
    daq = wire()
    try:
        daq.open([experiments.ACTUATOR])
        thermal = identify.thermal_for_backend(daq, experiments.ACTUATOR)
        lo, hi = identify.current_range(thermal)
        result = identify.identify(
            daq,
            experiments.ACTUATOR,
            identify.IdentifySettings(i_min_a=lo, i_max_a=hi),
            thermal,
            log_path=path,
            backend_info={"name": describe(daq)},
            progress=cb,
        )
    finally:
        daq.close()
    return result.model, path


def run_demo(
    out_dir: str | Path,
    *,
    plant: str | PlantConfig = "flexinol_90c",
    seed: int = 1,
    preset: str = "default",
    sensing: bool = True,
    progress: Progress | None = None,
    backend: Callable[[], DaqBackend] | None = None,
) -> DemoResult:
    """Runs the whole demo into `out_dir` (created; the previous run's logs there are replaced,
    no other file is touched: `wire_log_names`) on `plant` (a preset name or a `PlantConfig`,
    e.g. from `load_plant`), or on a simulated plugin wire (`backend()` makes a fresh one per
    run: a backend is opened once; its actuator is `experiments.ACTUATOR`), and returns where
    everything went. Parts run in spawned processes on a second core: a script calling this
    needs the `if __name__ == "__main__"` guard."""
    wire: Wire = PlantConfig.of(plant) if backend is None else backend
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # A log is created exclusively (never overwritten): a second run into the same folder
    # removes the previous run's logs first, by name, and no other file of the folder.
    for name in wire_log_names():
        (out / name).unlink(missing_ok=True)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    sensing_metrics: dict[str, Any] = {}
    # The sensing campaign shares nothing with the wire: it runs beside it, on another core.
    pool = ProcessPoolExecutor(1, mp_context=get_context("spawn")) if sensing else None
    with pool or nullcontext():
        shaft = pool.submit(_sensing, out / "sensing", seed) if pool else None
        logs, runs, id_log, model_path = _wire(out, wire, seed, preset, progress, timings)
        if shaft:
            sensing_metrics, timings["sensing"] = shaft.result()
    t3 = time.perf_counter()
    label = wire.describe() if isinstance(wire, PlantConfig) else describe(wire())
    sections = _sections(id_log, runs, label, seed, preset, sensing_metrics)
    report = write_report(out, sections, workers=2)
    timings["report"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    (out / "timings.json").write_text(json.dumps(timings, indent=2) + "\n")
    return DemoResult(out, report, model_path, logs, timings, sensing_metrics)


def _sensing(out: Path, seed: int) -> tuple[dict[str, Any], float]:
    """The sensing demo (`smactl.sensing.run_sensing_demo`) and how long it took, s."""
    from smactl.sensing import run_sensing_demo

    t = time.perf_counter()
    metrics = run_sensing_demo(out, seed=seed)
    return metrics, time.perf_counter() - t


def _wire(
    out: Path,
    wire: Wire,
    seed: int,
    preset: str,
    progress: Progress | None,
    timings: dict[str, float],
) -> tuple[list[Path], list[tuple[str, str, Path]], Path, Path]:
    """Identification, then every experiment with every controller; fills `timings`."""
    t0 = time.perf_counter()
    model, id_log = _identify(out, wire, seed, progress)
    model_path = save_model(model, out / "model.json")
    timings["identification"] = time.perf_counter() - t0
    logs = [id_log]
    runs: list[tuple[str, str, Path]] = []
    for name, ctrl in wire_runs():
        t1 = time.perf_counter()
        path = out / experiments.log_name(name, ctrl)
        cb = (lambda d, n, lab=f"{name} {ctrl}": progress(lab, d, n)) if progress else None
        sim, daq = (wire, None) if isinstance(wire, PlantConfig) else ("flexinol_90c", wire())
        experiments.run(
            name, ctrl, model, path, plant=sim, seed=seed, preset=preset, progress=cb, backend=daq
        )
        timings[f"{name}--{ctrl}"] = time.perf_counter() - t1
        logs.append(path)
        runs.append((name, ctrl, path))
    return logs, runs, id_log, model_path


def _sections(
    id_log: Path,
    runs: list[tuple[str, str, Path]],
    plant: str,
    seed: int,
    preset: str,
    sensing_metrics: dict[str, Any],
) -> ReportSections:
    """The report's parts, each read back from its log (two logs at a time: the sensing
    campaign is done by now, and reading MCAP in Python is a third of the report's time)."""
    prediction = None
    closed = []
    paths = [id_log, *(path for _, _, path in runs)]
    with ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool:
        ident, *logs = pool.map(RunData.from_mcap, paths)
    for (name, ctrl, _), run in zip(runs, logs, strict=True):
        if ctrl == "none":
            prediction = PredictionSection(run, experiments.ACTUATOR)
        else:
            closed.append(ExperimentRun(name, ctrl, run, experiments.ACTUATOR))
    notes = [
        f"Simulated plant `{plant}` (docs/plant.md), seed {seed}; controller preset "
        f"`{preset}`; period {experiments.TS * 1e3:g} ms."
    ]
    for name in experiments.EXPERIMENTS:
        notes.append(f"`{name}`: {experiments.define(name).notes}.")
    return ReportSections(
        title="smactl demo",
        intro="The simulated Flexinol wire identified, then controlled through the thesis's "
        "experiments (Srivastava 2016, sections 2.7 and 2.9) by the ANPMPC and the PID "
        "baseline. Every figure below is computed from the MCAP logs beside this report.",
        identification=IdentificationSection(ident, experiments.ACTUATOR),
        prediction=prediction,
        experiments=closed,
        notes=notes,
        extra_md=[_sensing_md(sensing_metrics)] if sensing_metrics else [],
    )


def _sensing_md(m: dict[str, Any]) -> str:
    """The sensing campaign's section (its figures in `sensing/`), from its metrics."""
    from smactl.sensing import report as sensing_report

    figs = {k: f"sensing/{v}" for k, v in m.get("figures", {}).items()}
    text = sensing_report.markdown(m.get("summary", {}), figs)
    return text.rstrip() + "\n\nThe campaign's logs and `sensing-report.md` are in `sensing/`."
