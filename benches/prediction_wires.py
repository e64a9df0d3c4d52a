"""Prediction figures on simulated wires (issue 18, must 6): identify each wire (the thesis
protocol, 13 levels, noise seed 1), record held-out runs on it (plant seed 2: the open-loop
random currents, the ANPMPC's 0.05 Hz sine and steps), all at strain noise `--noise`
(default 2e-5), and predict every record with `smactl.model.predict`: RMS against the true
strain of the open-loop model, the adaptive one-step prediction with the trend correction
(`smactl predict`'s default) and with the controller's bias filter, persistence (next = last
measured), and the N2-step (MPC horizon) prediction with each correction.

    python benches/prediction_wires.py [--wires flexinol_90c,...] [--random N [--first K]]
        [--noise 2e-5] [--jobs J] [--settings JSON]

The numbers in docs/mpc.md ("Predicting a record") come from this script.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from closed_loop_wires import chosen_wires, wire_arguments
from smactl import experiments, identify
from smactl.daq.sim import PlantConfig
from smactl.model.predict import predict

#: The held-out records: (experiment, controller, seconds; None = the whole experiment).
RECORDS = (
    ("open-loop-random", "none", None),
    ("sine-0.05hz", "anpmpc", None),
    ("steps", "anpmpc", 400.0),
)

Row = tuple[str, dict[str, float]]


def quiet(wire: PlantConfig, noise: float) -> PlantConfig:
    """The wire with its strain noise set to `noise`."""
    return replace(wire, params={**(wire.params or {}), "strain_noise_rms": noise})


def run_wire(job: tuple[str, PlantConfig, Path, float, str | None]) -> list[Row]:
    """Identifies one wire, records the held-out runs and predicts each; one row per record."""
    label, wire, out, noise, patch = job
    wire = quiet(wire, noise)
    model = identify.identify_simulated(wire, 1, actuator=experiments.ACTUATOR).model
    rows = []
    for name, ctrl, duration in RECORDS:
        path = out / label / experiments.log_name(name, ctrl)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.unlink(missing_ok=True)
        experiments.run(name, ctrl, model, path, plant=wire, seed=2, duration_s=duration)
        trend = predict(model, path, patch=patch).figures()
        bias = predict(model, path, patch={"correction": {"mode": "bias"}}).figures()
        figs = {f"{k}": v["rms"] for k, v in trend.items()}
        figs["one_step_bias"] = bias["one_step"]["rms"]
        figs["n_step_bias"] = bias["n_step"]["rms"]
        rows.append((name, figs))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    wire_arguments(ap)
    ap.add_argument("--noise", type=float, default=2e-5, help="strain noise RMS of every run")
    ap.add_argument("--settings", help="controller settings patch (JSON) for the trend rows")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="smactl-predict-"))
    wires = chosen_wires(args)
    t0 = time.perf_counter()
    print(
        "| wire | record | open loop | one-step trend | one-step bias | persistence "
        "| trend / persistence | N2 trend | N2 bias |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    jobs = [(label, wire, out, args.noise, args.settings) for label, wire in wires]
    worst = 0.0
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        for (label, _), rows in zip(wires, pool.map(run_wire, jobs), strict=True):
            for name, f in rows:
                ratio = f["one_step"] / f["persistence"]
                worst = max(worst, ratio)
                print(
                    f"| {label} | {name} | {f['open_loop']:.2e} | {f['one_step']:.2e} "
                    f"| {f['one_step_bias']:.2e} | {f['persistence']:.2e} | {ratio:.2f} "
                    f"| {f['n_step']:.2e} | {f['n_step_bias']:.2e} |"
                )
    print(f"\nworst one-step / persistence {worst:.2f}; {time.perf_counter() - t0:.0f} s; {out}")


if __name__ == "__main__":
    main()
