"""Closed-loop figures on the four simulated wires: identify each (the thesis protocol, 13
levels per family, seed 1), run every closed-loop experiment with the ANPMPC, the PID and the
oracle floor, and print the RMS against `strain_true` from the logs (as the demo's report).

    python benches/closed_loop_wires.py [--out DIR] [--wires flexinol_90c,flexinol_90c_thin]
        [--settings '{"convection_gain": 0.005}']

The numbers in docs/mpc.md ("Closed loop on the simulated wires") come from this script.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from smactl import experiments, identify
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.report import metrics_for_run
from smactl.runlog import RunData

RANGES = {"flexinol_90c_thin": (0.1, 0.3)}
CONTROLLERS = (*experiments.CONTROLLERS, experiments.ORACLE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="folder for the logs (default: a temporary one)")
    ap.add_argument(
        "--wires",
        default="flexinol_90c,flexinol_90c_plus10k,flexinol_90c_thermal10,flexinol_90c_thin",
    )
    ap.add_argument("--settings", help="controller settings patch (JSON) for the ANPMPC runs")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="smactl-wires-"))
    print("| wire | experiment | ANPMPC | PID | oracle |\n| --- | --- | --- | --- | --- |")
    t0 = time.perf_counter()
    for plant in args.wires.split(","):
        lo, hi = RANGES.get(plant, (0.15, 0.5))
        backend = SimBackend({experiments.ACTUATOR: PlantConfig(preset=plant, seed=1)})
        backend.open([experiments.ACTUATOR])
        try:
            s = identify.IdentifySettings(i_min_a=lo, i_max_a=hi)
            th = identify.thermal_for_plant(plant)
            model = identify.identify(backend, experiments.ACTUATOR, s, th).model
        finally:
            backend.close()
        patch = args.settings
        if (lo, hi) != (0.15, 0.5):
            extra = f'"u_min_a": {lo}, "u_max_a": {hi}'
            patch = "{" + extra + ("," + patch.strip()[1:] if patch else "}")
        for name in experiments.CLOSED_LOOP:
            rms = []
            for ctrl in CONTROLLERS:
                path = out / plant / experiments.log_name(name, ctrl)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.unlink(missing_ok=True)
                experiments.run(
                    name, ctrl, model, path, plant=plant, settings_json=patch, i_range=(lo, hi)
                )
                rms.append(metrics_for_run(RunData.from_mcap(path))["rms"])
            print(f"| {plant} | {name} | " + " | ".join(f"{v:.5f}" for v in rms) + " |")
    print(f"\n{time.perf_counter() - t0:.0f} s; logs in {out}")


if __name__ == "__main__":
    main()
