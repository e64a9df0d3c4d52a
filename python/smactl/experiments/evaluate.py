"""`smactl evaluate`: closed-loop experiments over simulated wires x plant seeds x disturbance
scenarios, each run with the ANPMPC, the PID and the oracle floor, reported as ratios (the
ANPMPC against the PID, each against the floor) in a table, a JSON and a CSV file.

One grid cell is (wire, experiment, scenario, seed); each of its three runs is one
`smactl.experiments.run` logged to MCAP, its figures computed from the log as the demo's report
does (`metrics_for_run`: over the periods after the experiment's lead-in, against the true
strain). Every wire is identified first (the thesis protocol over its current range, seed 1),
unless a model file is given for all of them.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.daq.plugins import create_backend, resolve_backend
from smactl.daq.sim import PlantConfig, load_plant
from smactl.experiments import runs, scenarios
from smactl.experiments.report import metrics_for_run
from smactl.experiments.scenarios import Scenario
from smactl.runlog import RunData

#: The controllers of every cell, in column order: the two compared and the floor.
CONTROLLERS = (*runs.CONTROLLERS, runs.ORACLE)
#: The tracking figures each run reports (keys of `metrics_for_run`).
FIGURES = ("rms", "max_error")
#: `--scenarios` word for an experiment's own scenario.
DEFAULT = "default"

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Grid:
    """What to run: wires (presets or plant files), experiments, scenarios (built-in names,
    files, or `default`), plant seeds; `duration_s` cuts every run short (None: whole);
    `backends`: third-party simulated backends (`module:Class`, each built with
    `backend_options`) as further wires, on which the seeds vary the scenarios only."""

    wires: tuple[str, ...]
    experiments: tuple[str, ...]
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    duration_s: float | None = None
    backends: tuple[str, ...] = ()
    backend_options: Mapping[str, Any] = field(default_factory=dict)

    def check(self) -> tuple[dict[str, Wire], dict[str, Scenario | None]]:
        """The wires and scenarios loaded (a bad one raises `ValueError` or `DaqError`, a
        backend that does not resolve `PluginError`, naming it)."""
        for name, items in (
            ("wires", self.wires),
            ("experiments", self.experiments),
            ("scenarios", self.scenarios),
            ("seeds", self.seeds),
        ):
            if not items:
                raise ValueError(f"{name}: give at least one")
            if len(set(items)) != len(items):
                raise ValueError(f"{name}: {list(items)} has duplicates")
        bad = [e for e in self.experiments if e not in runs.CLOSED_LOOP]
        if bad:
            raise ValueError(
                f"experiment(s) {bad}: expected closed-loop ones ({', '.join(runs.CLOSED_LOOP)})"
            )
        bad_seeds = [s for s in self.seeds if not 0 <= s < 1 << 64]
        if bad_seeds:
            raise ValueError(f"seed(s) {bad_seeds}: must be in [0, 2^64)")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"duration {self.duration_s!r}: must be a positive number of seconds")
        wires: dict[str, Wire] = {_wire_label(w): load_plant(w) for w in self.wires}
        for name in self.backends:
            resolve_backend(name)
            wires[name] = BackendWire(name, dict(self.backend_options))
        scens = {s: None if s == DEFAULT else scenarios.load(s) for s in self.scenarios}
        return wires, scens


@dataclass(frozen=True)
class BackendWire:
    """A wire behind a third-party simulated backend: a fresh `name(**options)` per run."""

    name: str
    options: Mapping[str, Any]


#: A grid's wire: smactl's simulated plant, or another simulated backend.
Wire = PlantConfig | BackendWire


def _wire_label(spec: str) -> str:
    return spec if spec in _core.Plant.presets() else Path(spec).stem


@dataclass
class Cell:
    """One grid cell's figures per controller, and its ratios."""

    wire: str
    experiment: str
    scenario: str
    seed: int
    figures: dict[str, dict[str, float]] = field(default_factory=dict)

    def ratio(self, a: str, b: str, key: str = "rms") -> float:
        """`a`'s figure over `b`'s (nan when either is missing or `b`'s is 0)."""
        x, y = self.figures[a][key], self.figures[b][key]
        return x / y if math.isfinite(x) and math.isfinite(y) and y > 0 else math.nan

    def row(self) -> dict[str, Any]:
        """A flat row (the CSV's and the JSON's)."""
        out: dict[str, Any] = {
            "wire": self.wire,
            "experiment": self.experiment,
            "scenario": self.scenario,
            "seed": self.seed,
        }
        for key in FIGURES:
            for c in CONTROLLERS:
                out[f"{c}_{key}"] = self.figures[c][key]
        out["anpmpc_per_pid"] = self.ratio("anpmpc", "pid")
        out["anpmpc_per_floor"] = self.ratio("anpmpc", runs.ORACLE)
        out["pid_per_floor"] = self.ratio("pid", runs.ORACLE)
        return out


@dataclass
class Evaluation:
    """The grid's cells and where its files went."""

    cells: list[Cell]
    out_dir: Path
    json_path: Path
    csv_path: Path

    def summary(self) -> list[dict[str, Any]]:
        """Per (experiment, scenario): geometric means and worst values of the ratios over the
        wires and seeds."""
        out = []
        keys = dict.fromkeys((c.experiment, c.scenario) for c in self.cells)
        for exp, scen in keys:
            cells = [c for c in self.cells if (c.experiment, c.scenario) == (exp, scen)]
            row: dict[str, Any] = {"experiment": exp, "scenario": scen, "cells": len(cells)}
            for name, (a, b) in _RATIOS.items():
                v = np.array([c.ratio(a, b) for c in cells])
                ok = v[np.isfinite(v)]
                row[f"{name}_geomean"] = float(np.exp(np.log(ok).mean())) if len(ok) else math.nan
                row[f"{name}_worst"] = float(ok.max()) if len(ok) else math.nan
            row["anpmpc_ahead"] = sum(c.ratio("anpmpc", "pid") < 1 for c in cells)
            out.append(row)
        return out


_RATIOS = {
    "anpmpc_per_pid": ("anpmpc", "pid"),
    "anpmpc_per_floor": ("anpmpc", runs.ORACLE),
    "pid_per_floor": ("pid", runs.ORACLE),
}

#: One run: (wire label, plant, model JSON, experiment, scenario spec or None, seed,
#: controller, log path, duration).
_Job = tuple[str, Wire, str, str, Scenario | None, int, str, Path, float | None]


def _identify(job: tuple[str, Wire, Path]) -> str:
    """Identifies one wire (seed 1, its own current range), saves the model; its JSON."""
    from smactl.model import identify, save_model

    _, wire, path = job
    assert isinstance(wire, PlantConfig)
    model = identify.identify_simulated(wire, 1, actuator=runs.ACTUATOR).model
    save_model(model, path)
    return model.to_json()


def _run(job: _Job) -> dict[str, float]:
    """One run, its tracking figures from its log."""
    _, wire, model_json, exp, scen, seed, ctrl, path, duration = job
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    where: dict[str, Any] = {"plant": wire}
    if isinstance(wire, BackendWire):
        where = {"backend": create_backend(wire.name, wire.options)}
    runs.run(
        exp,
        ctrl,
        _core.Model.from_json(model_json),
        path,
        **where,
        seed=seed,
        scenario=scen,
        duration_s=duration,
    )
    figs = metrics_for_run(RunData.from_mcap(path))
    return {k: float(figs[k]) for k in FIGURES}


def _map(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    pool: ProcessPoolExecutor | None,
    tick: Callable[[], None],
) -> list[Any]:
    """`fn` over `jobs`, in the pool when there is one, ticking once per finished job."""
    if pool is None:
        out = []
        for j in jobs:
            out.append(fn(j))
            tick()
        return out
    futures: dict[Future[Any], int] = {pool.submit(fn, j): i for i, j in enumerate(jobs)}
    results: list[Any] = [None] * len(jobs)
    for f in as_completed(futures):
        results[futures[f]] = f.result()
        tick()
    return results


def evaluate(
    grid: Grid,
    out_dir: str | Path,
    *,
    model: _core.Model | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
) -> Evaluation:
    """Runs `grid` into `out_dir` (created): models in `models/`, logs in
    `logs/WIRE/SCENARIO/seed-N/`, the cells in `evaluate.json` and `evaluate.csv`. `model`:
    one model for every wire instead of identifying each. `jobs` > 1 runs that many processes
    (spawned: a script calling this needs the `if __name__ == "__main__"` guard)."""
    wires, scens = grid.check()
    if grid.backends and model is None:
        raise ValueError(
            f"backends {list(grid.backends)}: give a model (--model): only smactl's own "
            "simulated wires are identified here"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs_n = len(wires) * len(grid.experiments) * len(scens) * len(grid.seeds) * len(CONTROLLERS)
    total = runs_n + (0 if model is not None else len(wires))
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, total)

    ctx = get_context("spawn")
    pool = ProcessPoolExecutor(jobs, mp_context=ctx) if jobs > 1 else None
    try:
        if model is None:
            id_jobs = [(w, p, out / "models" / f"{w}.json") for w, p in wires.items()]
            models = dict(zip(wires, _map(_identify, id_jobs, pool, tick), strict=True))
        else:
            models = dict.fromkeys(wires, model.to_json())
        cells: list[Cell] = []
        jobs_list: list[_Job] = []
        for w, plant in wires.items():
            for exp in grid.experiments:
                for scen in scens.values():
                    own = runs.define(exp).scenario
                    name = scen.name if scen is not None else f"{DEFAULT} ({own})"
                    for seed in grid.seeds:
                        cells.append(Cell(w, exp, name, seed))
                        d = out / "logs" / w / _slug(cells[-1].scenario) / f"seed-{seed}"
                        for c in CONTROLLERS:
                            path = d / runs.log_name(exp, c)
                            jobs_list.append(
                                (w, plant, models[w], exp, scen, seed, c, path, grid.duration_s)
                            )
        figures = iter(_map(_run, jobs_list, pool, tick))
    finally:
        if pool is not None:
            pool.shutdown()
    for cell in cells:
        for c in CONTROLLERS:
            cell.figures[c] = next(figures)
    result = Evaluation(cells, out, out / "evaluate.json", out / "evaluate.csv")
    _write(result, grid)
    return result


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in text)


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def _write(result: Evaluation, grid: Grid) -> None:
    rows = [c.row() for c in result.cells]
    doc = {
        "format": "smactl-evaluate",
        "grid": asdict(grid),
        "figures": "over t >= the experiment's lead-in, against strain_true (strain)",
        "cells": rows,
        "summary": result.summary(),
    }
    result.json_path.write_text(json.dumps(_clean(doc), indent=1) + "\n", encoding="utf-8")
    with result.csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def table(result: Evaluation) -> str:
    """The cells as a markdown table, then the summary per experiment and scenario."""
    head = "| wire | experiment | scenario | seed | ANPMPC | PID | floor | ANPMPC/PID | "
    head += "ANPMPC/floor | PID/floor |"
    lines = [head, "|" + " --- |" * 10]
    for c in result.cells:
        f = c.figures
        lines.append(
            f"| {c.wire} | {c.experiment} | {c.scenario} | {c.seed} | "
            + " | ".join(_num(f[k]["rms"]) for k in CONTROLLERS)
            + " | "
            + " | ".join(_ratio(c.ratio(a, b)) for a, b in _RATIOS.values())
            + " |"
        )
    lines += [
        "",
        "| experiment | scenario | cells | ANPMPC/PID (geo. mean, worst) | ANPMPC/floor "
        "(geo. mean, worst) | PID/floor (geo. mean, worst) | ANPMPC ahead |",
        "|" + " --- |" * 7,
    ]
    for s in result.summary():
        pairs = [f"{_ratio(s[f'{n}_geomean'])}, {_ratio(s[f'{n}_worst'])}" for n in _RATIOS]
        lines.append(
            f"| {s['experiment']} | {s['scenario']} | {s['cells']} | "
            + " | ".join(pairs)
            + f" | {s['anpmpc_ahead']} of {s['cells']} |"
        )
    return "\n".join(lines)


def _num(v: float) -> str:
    return f"{v:.5f}" if math.isfinite(v) else "n/a"


def _ratio(v: float) -> str:
    return f"{v:.2f}" if math.isfinite(v) else "n/a"


def parse_list(text: str, what: str, convert: Callable[[str], Any] = str) -> tuple[Any, ...]:
    """A comma-separated command-line list (`ValueError` naming `what` on a bad item)."""
    items: Iterable[str] = (t.strip() for t in text.split(","))
    out = []
    for item in items:
        if not item:
            continue
        try:
            out.append(convert(item))
        except ValueError:
            raise ValueError(f"{what}: {item!r} is not a valid item") from None
    return tuple(out)
