"""The whole control step from Python, the MPC solve beside the NumPy reference and a
general-purpose solver on the same problems, and simulated seconds per second.

    python benches/bench_step.py [--quick]

One process, one table. What is measured:

- `_core.Controller.step` (ANPM update + MPC solve, thesis and default presets) and
  `_core.ControllerBank.step` with 1 and 16 actuators per call, on a realistic state: each
  controller runs 10 s in closed loop on a wire (the controller's equations with 10 % more
  convection and the thesis camera's noise, as in `benches/control_step.rs`) tracking the
  0.05 Hz sine of the thesis, then 30 s are recorded and replayed from the snapshot (the replay
  is checked to reproduce the recorded commands bit for bit). Only the call is timed.
- The MPC problems those steps solved (taken from the controller's snapshots: adapted model,
  memory, temperature estimate, previous current, output correction, setpoint), each solved by
  the Rust LM through `_core.Mpc.solve`, by `reference.mpc_solve` (NumPy/Python, the same
  algorithm), and by scipy on the same cost (2.37) over the same prediction
  (`reference.mpc_residuals` with its exact Jacobian): `least_squares` (trf, bounds) and
  `minimize` (L-BFGS-B, bounds), started from the LM's first guess. The cost column is each
  solver's cost relative to the best found by anyone (including a tightly converged
  multi-start `least_squares`, untimed): `+0` is the optimum.
- Simulated seconds per wall second of the plant (`Plant.run`, `Plant.step` from a Python
  loop) and of a closed loop: `Plant.step` + `Controller.step` in a Python loop, and the
  daemon's loop body (`runner.ControlLoop` on `SimBackend`, logging off).

A measurement, not a test: numbers depend on the machine and its load (printed).
"""

from __future__ import annotations

import os

# One BLAS thread, set before NumPy loads: on a shared 2-core machine OpenBLAS's thread hand-offs
# cost milliseconds per call on 2-variable problems (L-BFGS-B measured 30x slower with the
# default), and the Rust solver is single-threaded too.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


import argparse
import datetime
import json
import math
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy
from scipy.optimize import least_squares, minimize

from smactl import _core
from smactl.daq.sim import SimBackend
from smactl.model import build_model
from smactl.runner import ActuatorSpec, ControlLoop

import tests_path  # noqa: F401  (tests/ on the path: the reference and the fixtures)

# isort: split
import reference as ref
from fixtures import synthetic_tables

TS = 0.03
WARMUP = 333
RECORD = 1000
THERMAL = ref.Thermal()


def model_json() -> str:
    t = synthetic_tables()

    def curves(levels: list[float], weights: list[list[float]]) -> list[dict[str, Any]]:
        return [
            {"level_c": lv, "weights": w, "rms": 0.0, "samples": 0}
            for lv, w in zip(levels, weights, strict=True)
        ]

    return build_model(
        _core.ThermalParams.thesis(),
        curves(t["foa_levels"], t["foa_weights"]),
        curves(t["fod_levels"], t["fod_weights"]),
        {"source": "bench_step.py: preisach::example_npm"},
    ).to_json()


class Wire:
    """The controller's equations with 10 % more convection, plus 4e-4 strain RMS noise."""

    def __init__(self, seed: int) -> None:
        self.th = _core.ThermalParams(h0=1.1 * 55.0)
        self.npm = _core.Npm(**synthetic_tables(), t0=self.th.ambient_c)
        self.t = self.th.ambient_c
        self.rng = np.random.default_rng(seed)

    def step(self, u: float) -> float:
        self.t = self.th.step(self.t, u, self.th.resistance_ohm, TS)
        return self.npm.step(self.t) + 4e-4 * float(self.rng.standard_normal())


def setpoint(k: int, phase: float) -> float:
    return 0.02 + 0.012 * math.sin(2.0 * math.pi * 0.05 * k * TS + phase)


@dataclass
class Recording:
    """A controller's snapshot after the warm-up, the inputs that follow, and its outputs."""

    preset: str
    start: str
    strain: list[float]
    setpoint: list[float]
    outputs: list[dict[str, Any]]
    snapshots: list[str] = field(default_factory=list)


def record(model: str, preset: str, seed: int, phase: float, snapshots: bool) -> Recording:
    c = _core.Controller(model, preset=preset)
    wire, u = Wire(seed), 0.0
    for k in range(WARMUP):
        u = c.step(wire.step(u), setpoint(k, phase))["command_a"]
    rec = Recording(preset, c.snapshot(), [], [], [])
    for k in range(WARMUP, WARMUP + RECORD):
        y, sp = wire.step(u), setpoint(k, phase)
        out = c.step(y, sp)
        u = out["command_a"]
        rec.strain.append(y)
        rec.setpoint.append(sp)
        rec.outputs.append(out)
        if snapshots:
            rec.snapshots.append(c.snapshot())
    return rec


@dataclass
class Row:
    """One line of the table."""

    what: str
    preset: str
    times_ns: list[int] = field(default_factory=list)
    per: int = 1
    cost: str = ""
    note: str = ""

    def median_us(self) -> float:
        return float(np.median(self.times_ns)) / 1e3 / self.per

    def p99_us(self) -> float:
        return float(np.percentile(self.times_ns, 99)) / 1e3 / self.per


# ---- the control step from Python -------------------------------------------------------------


def time_controller(model: str, rec: Recording, calls: int) -> Row:
    c = _core.Controller(model, preset=rec.preset)
    c.restore(rec.start)
    times: list[int] = []
    k, first_pass = 0, True
    step, clock = c.step, time.perf_counter_ns
    while len(times) < calls:
        if k == RECORD:
            c.restore(rec.start)
            k, first_pass = 0, False
        y, sp = rec.strain[k], rec.setpoint[k]
        t0 = clock()
        out = step(y, sp)
        times.append(clock() - t0)
        if first_pass and out["command_a"] != rec.outputs[k]["command_a"]:
            raise RuntimeError(f"replay differs from the recording at step {k}")
        k += 1
    return Row("Controller.step (whole step)", rec.preset, times)


def time_bank(model: str, recs: Sequence[Recording], calls: int) -> Row:
    n = len(recs)
    bank = _core.ControllerBank([model] * n, preset=recs[0].preset)
    strain = [np.array([r.strain[k] for r in recs]) for k in range(RECORD)]
    setp = [np.array([r.setpoint[k] for r in recs]) for k in range(RECORD)]
    res, valid, ol = np.full(n, np.nan), np.ones(n, dtype=bool), np.zeros(n)

    def restore() -> None:
        for i, r in enumerate(recs):
            bank.restore(i, r.start)

    restore()
    times: list[int] = []
    k, first_pass = 0, True
    clock = time.perf_counter_ns
    while len(times) < calls:
        if k == RECORD:
            restore()
            k, first_pass = 0, False
        t0 = clock()
        out = bank.step(strain[k], setp[k], res, valid, ol)
        times.append(clock() - t0)
        if first_pass and out["command_a"][0] != recs[0].outputs[k]["command_a"]:
            raise RuntimeError(f"bank replay differs from the recording at step {k}")
        k += 1
    return Row(f"ControllerBank.step, {n} per call (per actuator)", recs[0].preset, times, n)


# ---- the MPC problems of those steps ------------------------------------------------------------


@dataclass
class Problem:
    """The MPC input of one control step, as the controller posed it."""

    tables: dict[str, list[Any]]
    memory: str
    t: float
    u_prev: float
    r: float
    sp: float
    bias: float
    step_cost: float


def mpc_settings(rec: Recording) -> dict[str, Any]:
    """The MPC settings the recorded controller used (limits and period filled in)."""
    return dict(json.loads(rec.start)["settings"]["mpc"])


def problems(rec: Recording, s: dict[str, Any], every: int) -> list[Problem]:
    """Step k's problem: the state after step k (adapted model, memory, T, bias) and the
    command of step k-1 (clamped, as the controller does). `step_cost` is the cost the step
    reached if `s` are the recorded controller's settings, else nan."""
    r = json.loads(rec.start)["thermal"]["resistance_ohm"]
    same = s == mpc_settings(rec)
    out = []
    for k in range(1, RECORD, every):
        if rec.outputs[k]["fault"] != "none":
            continue
        prev, now = json.loads(rec.snapshots[k - 1]), json.loads(rec.snapshots[k])
        npm = now["anpm"]["npm"]
        tables = {
            "foa_levels": npm["foa"]["levels"],
            "foa_weights": npm["foa"]["weights"],
            "fod_levels": npm["fod"]["levels"],
            "fod_weights": npm["fod"]["weights"],
        }
        u_prev = min(max(prev["u_prev"], s["u_min"]), s["u_max"])
        out.append(
            Problem(
                tables,
                json.dumps(now["memory"]),
                now["t_est"],
                u_prev,
                r,
                rec.setpoint[k],
                now["bias"],
                rec.outputs[k]["mpc_cost"] if same else math.nan,
            )
        )
    return out


def ref_npm(p: Problem) -> ref._Npm:
    t = p.tables
    return ref._Npm(t["foa_levels"], t["foa_weights"], t["fod_levels"], t["fod_weights"])


def ref_problem(s: dict[str, Any], p: Problem, npm: ref._Npm, mem: ref._Mem) -> ref.MpcProblem:
    """`p` as the reference's MPC is given it."""
    return ref.MpcProblem(npm, THERMAL, s, p.t, mem, p.u_prev, p.r, [p.sp], p.bias)


def cost_at(s: dict[str, Any], p: Problem, u: Sequence[float]) -> float:
    """The normalised cost (2.37) at U, the terminal target computed as the solvers do."""
    npm, mem = ref_npm(p), ref._Mem.from_json(p.memory)
    t_term = terminal_target(s, p, npm, mem)[0]
    e, _ = ref.mpc_residuals(ref_problem(s, p, npm, mem), list(u), t_term)
    return float(e @ e)


def terminal_target(
    s: dict[str, Any], p: Problem, npm: ref._Npm, mem: ref._Mem
) -> tuple[float, float]:
    """(T used by the terminal residual, u_ff), as `mpc_solve` computes them."""
    t_target = u_ff = math.nan
    if s["init"] != "hold" or s["terminal_weight"] > 0.0:
        # One setpoint: a held one, so the hold band applies.
        y = p.sp - p.bias
        t_target, u_ff = ref.mpc_feedforward(npm, THERMAL, s, mem, p.r, p.t, y, s["hold_band"])
    return (t_target if math.isfinite(t_target) else p.t), u_ff


def scipy_solve(
    s: dict[str, Any],
    p: Problem,
    method: str,
    tight: bool = False,
    x0: Sequence[float] | None = None,
) -> tuple[np.ndarray, float, int]:
    """The same problem by a general-purpose bounded solver; returns (U, cost, evaluations)."""
    npm, mem = ref_npm(p), ref._Mem.from_json(p.memory)
    t_term, u_ff = terminal_target(s, p, npm, mem)
    given = ref_problem(s, p, npm, mem)
    nu, lo, hi = s["nu"], s["u_min"], s["u_max"]
    if x0 is None:
        hold = min(max(p.u_prev, lo), hi)
        first = u_ff if s["init"] != "hold" and math.isfinite(u_ff) else hold
        x0 = [first] * nu
    cache: dict[tuple[float, ...], tuple[np.ndarray, np.ndarray]] = {}

    def ej(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = tuple(u)
        if key not in cache:
            cache.clear()
            cache[key] = ref.mpc_residuals(given, list(u), t_term)
        return cache[key]

    if method == "least_squares":
        tol = 1e-15 if tight else 1e-8
        sol = least_squares(
            lambda u: ej(u)[0],
            np.asarray(x0),
            jac=lambda u: ej(u)[1],
            bounds=(lo, hi),
            method="trf",
            ftol=tol,
            xtol=tol,
            gtol=tol,
            max_nfev=2000 if tight else None,
        )
        u, nfev = sol.x, int(sol.nfev)
    else:

        def fg(u: np.ndarray) -> tuple[float, np.ndarray]:
            e, jac = ej(u)
            return float(e @ e), 2.0 * jac.T @ e

        sol = minimize(fg, np.asarray(x0), jac=True, method="L-BFGS-B", bounds=[(lo, hi)] * nu)
        u, nfev = sol.x, int(sol.nfev)
    e, _ = ej(u)
    return u, float(e @ e), nfev


def best_costs(s: dict[str, Any], ps: Sequence[Problem]) -> list[float]:
    """The lowest cost found per problem by a tight multi-start least_squares (untimed)."""
    lo, hi = s["u_min"], s["u_max"]
    starts = [None, [lo] * s["nu"], [hi] * s["nu"], [0.5 * (lo + hi)] * s["nu"]]
    return [min(scipy_solve(s, p, "least_squares", True, x0)[1] for x0 in starts) for p in ps]


def excess(costs: Sequence[float], best: Sequence[float]) -> str:
    """Median and worst cost above the best known, relative, and how many are above 1e-6
    (a local minimum, or not converged)."""
    rel = [c / b - 1.0 if b > 0 else c - b for c, b in zip(costs, best, strict=True)]
    above = sum(r > 1e-6 for r in rel)
    return f"+{np.median(rel):.1e} (worst +{max(rel):.1e}; {above}/{len(rel)} above 1e-6)"


def time_solvers(
    label: str, s: dict[str, Any], ps: Sequence[Problem], reps: int, ref_reps: int
) -> list[Row]:
    th = _core.ThermalParams.thesis()
    mpc = _core.Mpc.with_model(**ps[0].tables, settings=s, thermal=th)
    rust = Row("Mpc.solve (Rust LM)", label)
    rust_cost, rust_iters, step_match = [], [], 0
    for p in ps:
        mpc.set_model(**p.tables)
        mpc.set_memory_json(p.memory)
        for _ in range(reps):
            t0 = time.perf_counter_ns()
            sol = mpc.solve(p.t, p.u_prev, p.r, p.sp, p.bias)
            rust.times_ns.append(time.perf_counter_ns() - t0)
        rust_cost.append(float(sol["cost"]))  # type: ignore[arg-type]
        rust_iters.append(int(sol["iterations"]))  # type: ignore[call-overload]
        step_match += rust_cost[-1] == p.step_cost
    rust.note = f"mean iterations {np.mean(rust_iters):.1f}; {len(ps)} problems"
    if all(math.isfinite(p.step_cost) for p in ps):
        rust.note += f"; same cost as in the step: {step_match}/{len(ps)}"

    numpy_ref = Row("reference.mpc_solve (NumPy, same LM)", label)
    ref_cost = []
    for p in ps:
        npm, mem = ref_npm(p), ref._Mem.from_json(p.memory)
        for _ in range(ref_reps):
            t0 = time.perf_counter_ns()
            sol = ref.mpc_solve(ref_problem(s, p, npm, mem))
            numpy_ref.times_ns.append(time.perf_counter_ns() - t0)
        ref_cost.append(float(sol["cost"]))

    rows = [rust, numpy_ref]
    solver_costs = []
    for method, name in [
        ("least_squares", "scipy least_squares (trf)"),
        ("lbfgsb", "scipy minimize L-BFGS-B"),
    ]:
        row, costs, nfev = Row(name, label), [], []
        for p in ps:
            for _ in range(ref_reps):
                t0 = time.perf_counter_ns()
                _, c, n = scipy_solve(s, p, method)
                row.times_ns.append(time.perf_counter_ns() - t0)
            costs.append(c)
            nfev.append(n)
        row.note = f"mean evaluations {np.mean(nfev):.1f}"
        rows.append(row)
        solver_costs.append(costs)

    best = best_costs(s, ps)
    best = [
        min(b, *cs)
        for b, cs in zip(best, zip(rust_cost, ref_cost, *solver_costs, strict=True), strict=True)
    ]
    for row, costs in zip(rows, [rust_cost, ref_cost, *solver_costs], strict=True):
        row.cost = excess(costs, best)
    agree = max(
        abs(a - b) / max(abs(a), abs(b), 1e-300) for a, b in zip(rust_cost, ref_cost, strict=True)
    )
    numpy_ref.note = f"cost vs Rust: max rel diff {agree:.1e}"
    return rows


# ---- simulated seconds per second -------------------------------------------------------------


def sim_rate(
    what: str, preset: str, steps: int, run: Callable[[int], float | tuple[float, float]]
) -> Row:
    """`run(steps)` returns the wall time of its timed part (s); the plant loops also return
    the tracking RMS against `strain_true` over the second half, as `(wall, rms)`."""
    out = run(steps)
    wall, rms = out if isinstance(out, tuple) else (out, math.nan)
    row = Row(what, preset, [round(wall * 1e9)], steps)
    row.note = f"{steps * TS / wall:,.0f} simulated s per s"
    if math.isfinite(rms):
        row.note += f", tracking RMS {rms:.1e}"
    return row


def warm_plant() -> _core.Plant:
    """The drive of `plant/step_30ms` in benches/core.rs: 30 s at 0.42 A (untimed), then..."""
    p = _core.Plant(seed=1)
    p.run(np.full(1000, 0.42), TS)
    return p


def currents(steps: int) -> np.ndarray:
    """...0.4 + 0.05 sin(0.006 k) A, through the middle of the transformation."""
    return 0.4 + 0.05 * np.sin(np.arange(1, steps + 1) * TS * 0.2)


def plant_run(steps: int) -> float:
    p, u = warm_plant(), currents(steps)
    t0 = time.perf_counter_ns()
    p.run(u, TS)
    return (time.perf_counter_ns() - t0) / 1e9


def plant_step_loop(steps: int) -> float:
    p, u = warm_plant(), currents(steps).tolist()
    t0 = time.perf_counter_ns()
    for x in u:
        p.step(x, TS)
    return (time.perf_counter_ns() - t0) / 1e9


def rms_second_half(err: Sequence[float]) -> float:
    tail = err[len(err) // 2 :]
    return math.sqrt(sum(e * e for e in tail) / len(tail))


def closed_loop_bare(model: str, preset: str) -> Callable[[int], tuple[float, float]]:
    def run(steps: int) -> tuple[float, float]:
        p, c, u = _core.Plant(seed=1), _core.Controller(model, preset=preset), 0.0
        err = []
        t0 = time.perf_counter_ns()
        for k in range(steps):
            s = p.step(u, TS)
            sp = setpoint(k, 0.0)
            u = c.step(s["strain"], sp)["command_a"]
            err.append(s["strain_true"] - sp)
        return (time.perf_counter_ns() - t0) / 1e9, rms_second_half(err)

    return run


def closed_loop_runner(model: str, preset: str) -> Callable[[int], tuple[float, float]]:
    def run(steps: int) -> tuple[float, float]:
        daq = SimBackend(seed=1)
        daq.open(["w"])
        loop = ControlLoop(daq, [ActuatorSpec("w", model, preset=preset)], TS)
        err = []
        t0 = time.perf_counter_ns()
        for k in range(steps):
            loop.set_setpoint("w", setpoint(k, 0.0))
            out = loop.period()["w"]
            err.append(out["strain_true"] - out["setpoint"])
            daq.advance(TS)
        wall = (time.perf_counter_ns() - t0) / 1e9
        daq.close()
        return wall, rms_second_half(err)

    return run


# ---- criterion, in the same run ----------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
CRITERION_BENCHES = ("core", "control_step")


def run_criterion(log: Path) -> float:
    """Runs the criterion benches (output to `log`); returns the start time (epoch s)."""
    start = time.time()
    cmd = ["cargo", "bench", "-p", "smactl-core"]
    for b in CRITERION_BENCHES:
        cmd += ["--bench", b]
    print(f"# {' '.join(cmd)}  (output: {log})", flush=True)
    with log.open("w") as f:
        subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, check=True)
    return start


def criterion_rows(since: float) -> list[str]:
    """Markdown rows of every criterion result written after `since`: the median with its
    95 % interval, per actuator for the batch groups, and actuators per core at 30 ms."""
    meta = subprocess.run(
        ["cargo", "metadata", "--no-deps", "--format-version", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    target = Path(json.loads(meta.stdout)["target_directory"]) / "criterion"
    found = []
    for bench in target.glob("**/new/benchmark.json"):
        est_path = bench.with_name("estimates.json")
        if bench.stat().st_mtime >= since and est_path.exists():
            found.append((json.loads(bench.read_text()), json.loads(est_path.read_text())))

    def order(item: tuple[dict[str, Any], dict[str, Any]]) -> tuple[str, int, str]:
        v = item[0].get("value_str") or ""
        return item[0]["group_id"], int(v) if v.isdigit() else 0, item[0]["full_id"]

    rows = []
    for b, est in sorted(found, key=order):
        med = est["median"]
        n = (b.get("throughput") or {}).get("Elements", 1)
        lo, hi = (
            med["confidence_interval"]["lower_bound"],
            med["confidence_interval"]["upper_bound"],
        )
        per = med["point_estimate"] / n
        cores = (
            f"{TS / (per * 1e-9):,.0f}"
            if b["full_id"].startswith(("control_step", "step_batch"))
            else ""
        )
        rows.append(
            f"| {b['full_id']} | {fmt_ns(med['point_estimate'])} | "
            f"{fmt_ns(lo)} .. {fmt_ns(hi)} | {fmt_ns(per) if n > 1 else ''} | {cores} |"
        )
    return rows


def fmt_ns(ns: float) -> str:
    if ns >= 1e6:
        return f"{ns / 1e6:.3g} ms"
    if ns >= 1e3:
        return f"{ns / 1e3:.3g} us"
    return f"{ns:.3g} ns"


# ---- main ---------------------------------------------------------------------------------------


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few calls, to check the script runs")
    ap.add_argument(
        "--criterion",
        action="store_true",
        help=f"first run the criterion benches {CRITERION_BENCHES} and print their medians",
    )
    args = ap.parse_args()
    q = args.quick
    calls, bank_calls = (300, 100) if q else (20_000, 4000)
    every, reps, ref_reps = (100, 3, 1) if q else (5, 20, 1)
    sim_steps = 300 if q else 10_000

    print(f"# bench_step.py, {datetime.datetime.now().isoformat(timespec='seconds')}")
    print(
        f"# {platform.node()}: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; load average at start {load()}"
    )
    print(
        f"# Python {sys.version.split()[0]}, NumPy {np.__version__}, SciPy {scipy.__version__}, "
        f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}"
    )
    crit: list[str] = []
    if args.criterion:
        since = run_criterion(Path("/tmp") / f"smactl-criterion-{os.getpid()}.txt")
        crit = criterion_rows(since)
        print(f"# load average after criterion {load()}")
    model = model_json()
    rows: list[Row] = []
    recordings: dict[str, list[Recording]] = {}
    for preset in ("thesis", "default"):
        recs = [record(model, preset, 100 + i, 0.1 * i, i == 0) for i in range(16)]
        recordings[preset] = recs
        out0 = recs[0].outputs
        err = [y - sp for y, sp in zip(recs[0].strain, recs[0].setpoint, strict=True)]
        row = time_controller(model, recs[0], calls)
        row.note = (
            f"mean MPC iterations {np.mean([o['mpc_iterations'] for o in out0]):.2f}, "
            f"EKF updated {sum(o['ekf_status'] == 0 for o in out0)}/{RECORD}, "
            f"tracking RMS {math.sqrt(np.mean(np.square(err))):.1e}"
        )
        rows.append(row)
        rows.append(time_bank(model, recs[:1], bank_calls))
        rows.append(time_bank(model, recs, bank_calls))
    thesis, default = recordings["thesis"][0], recordings["default"][0]
    # The thesis run never leaves the flat part of the hysteresis (below A_s, dy/dT = 0), so
    # its problems have a zero gradient; the thesis settings on the default run's states are
    # the comparison with a slope.
    for label, s, states in [
        ("thesis", mpc_settings(thesis), thesis),
        ("thesis, default run's states", mpc_settings(thesis), default),
        ("default", mpc_settings(default), default),
    ]:
        rows.extend(time_solvers(label, s, problems(states, s, every), reps, ref_reps))
    rows.append(sim_rate("Plant.run (one call)", "-", sim_steps, plant_run))
    rows.append(sim_rate("Plant.step, Python loop", "-", sim_steps, plant_step_loop))
    for preset in ("thesis", "default"):
        rows.append(
            sim_rate(
                "closed loop: Plant.step + Controller.step",
                preset,
                sim_steps,
                closed_loop_bare(model, preset),
            )
        )
        rows.append(
            sim_rate(
                "closed loop: ControlLoop + SimBackend",
                preset,
                sim_steps,
                closed_loop_runner(model, preset),
            )
        )

    if crit:
        print()
        print("Rust, criterion (median of the samples, 95 % interval; actuators per core at")
        print("30 ms = 30 ms / the time per actuator).")
        print()
        print("| benchmark | median | 95 % interval | per actuator | actuators per core |")
        print("| --- | ---: | ---: | ---: | ---: |")
        print("\n".join(crit))
    print()
    print("Python. Time per call (per actuator for the bank; per 30 ms period for the simulations,")
    print("whose median column is the mean of one long run).")
    print()
    print("| what | preset | calls | median us | p99 us | cost above best | notes |")
    print("| --- | --- | ---: | ---: | ---: | --- | --- |")
    for r in rows:
        p99 = f"{r.p99_us():.2f}" if len(r.times_ns) > 1 else "-"
        calls_n = len(r.times_ns) if len(r.times_ns) > 1 else r.per
        print(
            f"| {r.what} | {r.preset} | {calls_n} | {r.median_us():.2f} | {p99} | {r.cost} | "
            f"{r.note} |"
        )
    print()
    print(f"# load average at end {load()}")


if __name__ == "__main__":
    main()
