"""Side-by-side timing of one MPC solve: the Rust core (through the binding), the NumPy
reference, and scipy's bounded least squares on the same cost, on the same random problems.

Run: `python benches/bench_mpc.py [--cases 200] [--repeat 5]` (a script, not a test). The Rust
time includes the Python call and the dict it returns; `cargo bench -p smactl-core -- mpc`
times the core alone.
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares

import smactl._core as core

import tests_path  # noqa: F401  (tests/ on the path: the reference and the fixtures)

# isort: split
import reference as ref
from fixtures import synthetic_tables


def synthetic() -> tuple[list[float], list[list[float]], list[float], list[list[float]]]:
    """The synthetic SMA-like wire of the core's tests (13 FOA + 13 FOD curves)."""
    t = synthetic_tables()
    return t["foa_levels"], t["foa_weights"], t["fod_levels"], t["fod_weights"]


def per_call_us(fn: Callable[[], object], repeat: int) -> float:
    """Median over `repeat` runs of the time of one call, in microseconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


Problem = tuple[str, object, float, float, float, float]


def run_rust(mpc: core.Mpc, problems: list[Problem]) -> None:
    for sn, _, t, up, sp, b in problems:
        mpc.solve(t, up, 2.0, sp, b, memory=sn)


def run_reference(npm: object, th: object, s: dict, problems: list[Problem]) -> list[float]:
    return [
        ref.mpc_solve(ref.MpcProblem(npm, th, s, t, m, up, 2.0, [sp], b))["cost"]
        for _, m, t, up, sp, b in problems
    ]


def run_scipy(
    npm: object, th: object, s: dict, problems: list[Problem], sols: list[dict]
) -> list[float]:
    """Bounded trust-region least squares from the LM's own first guess, analytic Jacobian."""
    lo, hi = s["u_min"], s["u_max"]
    out = []
    for (_, m, t, up, sp, b), sol in zip(problems, sols, strict=True):
        tt = sol["t_target"] if math.isfinite(sol["t_target"]) else t
        a = ref.MpcProblem(npm, th, s, t, m, up, 2.0, [sp], b)
        u_ff = sol["u_ff"] if math.isfinite(sol["u_ff"]) else up
        start = u_ff if s["init"] == "feedforward" else up
        x0 = np.full(s["nu"], np.clip(start, lo + 1e-12, hi - 1e-12))
        r = least_squares(
            lambda u, a=a, tt=tt: ref.mpc_residuals(a, u, tt)[0],
            x0,
            jac=lambda u, a=a, tt=tt: ref.mpc_residuals(a, u, tt)[1],
            bounds=(lo, hi),
        )
        out.append(float(r.fun @ r.fun))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    tables = synthetic()
    npm = ref._Npm(*tables)
    th = ref.Thermal()
    rng = np.random.default_rng(1)
    print(f"{args.cases} random problems (synthetic wire, random memory, state, setpoint, bias)")
    print(
        f"{'preset':>8} {'solver':>24} {'us/solve':>10} {'x Rust':>8} "
        f"{'cost/LM (median)':>17} {'(max)':>8}"
    )
    for preset in ("thesis", "default"):
        mpc = core.Mpc.with_model(*tables, preset=preset)
        s = mpc.settings
        lo, hi = s["u_min"], s["u_max"]
        problems = []
        for _ in range(args.cases):
            hist = list(rng.uniform(25.0, 135.0, size=int(rng.integers(1, 9))))
            mpc.reset(hist[0])
            for t in hist:
                mpc.observe(t)
            snap = mpc.memory_json()
            c = (hist[-1], float(rng.uniform(lo, hi)), float(rng.uniform(0.0, 0.04)))
            problems.append((snap, ref._Mem.from_json(snap), *c, float(rng.uniform(-3e-3, 3e-3))))

        sols = [mpc.solve(t, up, 2.0, sp, b, memory=sn) for sn, _, t, up, sp, b in problems]

        n = len(problems)
        t_rust = per_call_us(functools.partial(run_rust, mpc, problems), args.repeat) / n
        lm = np.array([x["cost"] for x in sols])
        rows = [("Rust LM (binding)", t_rust, lm)]
        t0 = time.perf_counter()
        ref_costs = np.array(run_reference(npm, th, s, problems))
        rows.append(("NumPy reference LM", (time.perf_counter() - t0) * 1e6 / n, ref_costs))
        t0 = time.perf_counter()
        sc = np.array(run_scipy(npm, th, s, problems, sols))
        rows.append(("scipy least_squares trf", (time.perf_counter() - t0) * 1e6 / n, sc))
        for name, us, costs in rows:
            ratio = costs / np.maximum(lm, 1e-300)
            print(
                f"{preset:>8} {name:>24} {us:10.1f} {us / t_rust:8.1f} "
                f"{np.median(ratio):17.6f} {np.max(ratio):8.3f}"
            )


if __name__ == "__main__":
    main()
