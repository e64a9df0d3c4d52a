"""Closed-loop figures on simulated wires: identify each (the thesis protocol, 13 levels per
family, over the wire's current range, seed 1), run every closed-loop experiment with the
ANPMPC, the PID and the oracle floor, and print the RMS against `strain_true` from the logs
(as the demo's report).

    python benches/closed_loop_wires.py [--out DIR] [--wires flexinol_90c,my-wire.toml]
        [--random N [--first K]] [--settings '{"convection_gain": 0.005}'] [--seeds 1,2,3]
        [--jobs J]

`--wires` takes presets and plant files (docs/plant.md); `--random N` adds N wires drawn
from `random_wire(K)`, K = first .. first + N - 1: wires that are not in this repository,
for the pipeline as a user with another wire runs it. `--seeds` runs every experiment with
each plant seed (its noise and disturbances; the identification keeps seed 1) and prints the
means. `--scenario` runs every closed-loop experiment under that disturbance scenario
(docs/experiments.md; default: each experiment's own). A run in parts (the steps' staircase and
jumps) has a row per part too, not counted in the summary line. A second table has the steps'
current slew, mean settling time and settled RMS, the oracle's beside them (its floor). The
numbers in docs/mpc.md ("Closed loop on the simulated wires", "Wires not in this repository")
come from this script.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from smactl import _core, experiments, identify
from smactl.daq.sim import PlantConfig, load_plant
from smactl.experiments.report import metrics_for_run, part_metrics
from smactl.runlog import RunData

CONTROLLERS = (*experiments.CONTROLLERS, experiments.ORACLE)
PRESETS = "flexinol_90c,flexinol_90c_plus10k,flexinol_90c_thermal10,flexinol_90c_thin"
#: Morgan's exponent for a thin horizontal cylinder (the plant's convection law).
MORGAN_N = 0.148


def random_wire(k: int) -> PlantConfig:
    """Wire `k` of a family around `flexinol_90c`: diameter 0.1-0.38 mm (log-uniform), length
    5-20 cm; convection scaled with the diameter as the plant's law says (70 % of the wires,
    the others keep 0.254 mm's coefficient) and then x0.8-1.25; transformation temperatures
    shifted -20..+15 K with each window 0.7-1.3 x as wide; latent heat 0-30 J/g; the
    Clausius-Clapeyron slope x0.7-1.3; transformation strain 3-5 %; the spring's rate x0.5-2
    and pre-tension x0.8-1.2 of the cross-section's share; camera noise x0.5-2."""
    r = np.random.default_rng(1000 + k)
    ref = _core.Plant.preset_params("flexinol_90c")
    d = float(np.exp(r.uniform(np.log(0.1e-3), np.log(0.38e-3))))
    dr = d / ref["diameter_m"]
    p = {"diameter_m": d, "length_m": float(r.uniform(0.05, 0.2))}
    h = ref["h_ref_w_per_m2_k"] * (dr ** (3 * MORGAN_N - 1) if r.uniform() < 0.7 else 1.0)
    p["h_ref_w_per_m2_k"] = h * float(r.uniform(0.8, 1.25))
    shift, wa, wm = float(r.uniform(-20, 15)), float(r.uniform(0.7, 1.3)), r.uniform(0.7, 1.3)
    p["as_c"], p["mf_c"] = ref["as_c"] + shift, ref["mf_c"] + shift
    p["af_c"] = p["as_c"] + wa * (ref["af_c"] - ref["as_c"])
    p["ms_c"] = p["mf_c"] + float(wm) * (ref["ms_c"] - ref["mf_c"])
    p["latent_heat_j_per_kg"] = float(r.uniform(0, 30e3))
    p["cc_slope_pa_per_k"] = ref["cc_slope_pa_per_k"] * float(r.uniform(0.7, 1.3))
    p["eps_l"] = float(r.uniform(0.03, 0.05))
    p["spring_k_n_per_m"] = ref["spring_k_n_per_m"] * dr * dr * float(r.uniform(0.5, 2))
    p["spring_force_n"] = ref["spring_force_n"] * dr * dr * float(r.uniform(0.8, 1.2))
    p["strain_noise_rms"] = ref["strain_noise_rms"] * float(r.uniform(0.5, 2))
    p["max_current_a"] = 3.0
    return PlantConfig(params=p)


#: Step figures of the second table, (metrics key, header, format).
STEP_FIGURES = (
    ("slew_a_per_s", "slew A/s", ".2f"),
    ("settling_time_s_mean", "settling s", ".1f"),
    ("settled_rms", "settled RMS", ".5f"),
)

Rows = list[tuple[str, list[float]]]


def run_wire(
    job: tuple[str, PlantConfig, Path, str | None, tuple[int, ...], str | None],
) -> tuple[tuple[float, float], Rows, Rows]:
    """Identifies one wire and runs every closed-loop experiment with each controller and
    plant seed; returns the current range it was identified over, the RMS rows and the step
    figures (ANPMPC, PID, oracle per figure), means over the seeds."""
    label, wire, out, settings, seeds, scenario = job
    ident = identify.identify_simulated(wire, 1, actuator=experiments.ACTUATOR)
    s = ident.data.settings
    rows, steps = [], []
    for name in experiments.CLOSED_LOOP:
        figs = {ctrl: [] for ctrl in CONTROLLERS}
        parts: dict[str, dict[str, list[float]]] = {}
        for ctrl in CONTROLLERS:
            for seed in seeds:
                path = out / label / f"{seed}" / experiments.log_name(name, ctrl)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.unlink(missing_ok=True)
                patch = settings if ctrl == "anpmpc" else None
                experiments.run(
                    name,
                    ctrl,
                    ident.model,
                    path,
                    plant=wire,
                    seed=seed,
                    settings_json=patch,
                    scenario=scenario,
                )
                run = RunData.from_mcap(path)
                figs[ctrl].append(metrics_for_run(run))
                for part, m in part_metrics(run).items():
                    parts.setdefault(part, {c: [] for c in CONTROLLERS})[ctrl].append(m["rms"])
        rows.append((name, [float(np.mean([f["rms"] for f in figs[c]])) for c in CONTROLLERS]))
        for part, by_ctrl in parts.items():
            rows.append((f"{name}, {part}", [float(np.mean(by_ctrl[c])) for c in CONTROLLERS]))
        if name == "steps":
            steps = [
                (key, [float(np.nanmean([f[key] for f in figs[c]])) for c in CONTROLLERS])
                for key, _, _ in STEP_FIGURES
            ]
    return (s.i_min_a, s.i_max_a), rows, steps


def wire_arguments(ap: argparse.ArgumentParser) -> None:
    """The options that choose the wires and where their logs go (shared with
    `prediction_wires.py`)."""
    ap.add_argument("--out", help="folder for the logs (default: a temporary one)")
    ap.add_argument("--wires", default=PRESETS, help="presets and plant files, comma-separated")
    ap.add_argument("--random", type=int, default=0, help="add this many random wires")
    ap.add_argument("--first", type=int, default=0, help="index of the first random wire")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="wires in parallel")


def chosen_wires(args: argparse.Namespace) -> list[tuple[str, PlantConfig]]:
    """The wires `wire_arguments` chose: `(label, plant)` each."""
    wires = [(w, load_plant(w)) for w in args.wires.split(",") if w]
    return wires + [
        (f"random-{k}", random_wire(k)) for k in range(args.first, args.first + args.random)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    wire_arguments(ap)
    ap.add_argument("--settings", help="controller settings patch (JSON) for the ANPMPC runs")
    ap.add_argument("--seeds", default="1", help="plant seeds of the experiments (means shown)")
    ap.add_argument("--scenario", help="disturbance scenario (default: each experiment's own)")
    args = ap.parse_args()
    seeds = tuple(int(v) for v in args.seeds.split(","))
    out = Path(args.out or tempfile.mkdtemp(prefix="smactl-wires-"))
    wires = chosen_wires(args)
    t0 = time.perf_counter()
    print("| wire | current range | experiment | ANPMPC | PID | oracle |")
    print("| --- | --- | --- | --- | --- | --- |")
    jobs = [(label, wire, out, args.settings, seeds, args.scenario) for label, wire in wires]
    ahead, ratios, step_rows = 0, [], []
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        for (label, _), (span, rows, steps) in zip(wires, pool.map(run_wire, jobs), strict=True):
            lo, hi = span
            step_rows.append((label, steps))
            for name, (mpc, pid, oracle) in rows:
                mark = "" if mpc < pid else " **PID ahead**"
                if name in experiments.CLOSED_LOOP:  # a run's parts are not counted again
                    ahead += mpc < pid
                    ratios.append(math.log(mpc / oracle))
                print(
                    f"| {label} | {lo * 1e3:.0f}-{hi * 1e3:.0f} mA | {name} | {mpc:.5f}{mark} "
                    f"| {pid:.5f} | {oracle:.5f} |"
                )
    n = len(ratios)
    print(f"\nANPMPC ahead of the PID in {ahead} of {n} cases; ANPMPC / oracle geometric mean")
    print(
        f"{math.exp(sum(ratios) / max(n, 1)):.2f}; {time.perf_counter() - t0:.0f} s; logs in {out}"
    )
    heads = " | ".join(f"{h} (ANPMPC / PID / oracle)" for _, h, _ in STEP_FIGURES)
    print(f"\n| wire | {heads} |")
    print("| --- |" + " --- |" * len(STEP_FIGURES))
    for label, steps in step_rows:
        pairs = zip(steps, STEP_FIGURES, strict=True)
        cells = [f"{a:{fmt}} / {b:{fmt}} / {c:{fmt}}" for (_, (a, b, c)), (_, _, fmt) in pairs]
        print(f"| {label} | " + " | ".join(cells) + " |")
    for label, wire in wires:
        if label.startswith("random"):
            print(f"{label}: {wire.describe()}")


if __name__ == "__main__":
    main()
