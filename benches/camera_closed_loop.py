"""The staircase (`steps` experiment) closed on camera strain against the same closed on the
simulated wire's direct strain measurement: the ANPMPC on the package's default model, the same
wire and seed, the camera's strain from frames of the synthetic camera (`smactl.daq.camera`,
`source = "synthetic"`) rendered at the wire's true strain and measured.

    python benches/camera_closed_loop.py [--duration 300]

Prints the tracking RMS (strain_true against the setpoint, after the 10 s lead-in) of both and
their ratio. The direct strain is the sim's measurement model (white 4e-4 plus a 1e-4 quantum:
docs/plant.md); the camera's has its own (rendered sensor noise through the centroids). Each
camera period renders a 1032 x 250 frame (about 20 ms): 300 s of experiment is 10,000 frames.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from smactl import _core
from smactl.daq.camera import CameraBackend
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.experiments.runs import ACTUATOR, TS, define, strain_range
from smactl.model.files import identified_range, load_model
from smactl.runner import ActuatorSpec, ControlLoop

MODEL = Path(__file__).resolve().parent.parent / "python/smactl/data/default_model.json"


def run(camera: bool, duration: float) -> float:
    """Tracking RMS of one run (after the lead-in)."""
    model = load_model(MODEL)
    lo, hi = identified_range(model)
    settings = f'{{"u_min_a": {lo}, "u_max_a": {hi}}}'
    exp = define("steps", lo, hi)
    hot, cold = strain_range(model)
    wire = PlantConfig.of("flexinol_90c").with_drive(model.thermal.input, model.thermal.supply_v)
    sim = SimBackend({ACTUATOR: replace(wire, seed=1)})
    backend = (
        CameraBackend(cameras={ACTUATOR: {"source": "synthetic"}}, backend=sim) if camera else sim
    )
    backend.open([ACTUATOR])
    spec = ActuatorSpec(ACTUATOR, model.to_json(), settings, "default", "mpc")
    loop = ControlLoop(backend, [spec], TS)
    ahead = len(loop.preview_times(ACTUATOR, 0.0))
    n = round(min(exp.duration_s, duration) / TS)
    targets = [hot + exp.reference(k * TS) * (cold - hot) for k in range(n + ahead)]
    errors = []
    for k in range(n):
        loop.set_setpoint(ACTUATOR, targets[k], targets[k + 1 : k + 1 + ahead])
        loop.period()
        if k * TS >= exp.lead_in_s:
            errors.append(sim.plant(ACTUATOR).strain_true - targets[k])
        backend.advance(TS)
    backend.close()
    return float(math.sqrt(np.mean(np.square(errors))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=300.0, help="seconds of the experiment")
    args = ap.parse_args()
    out = {}
    for camera in (False, True):
        t0 = time.perf_counter()
        out[camera] = run(camera, args.duration)
        name = "camera strain" if camera else "direct strain"
        print(f"{name}: tracking RMS {out[camera]:.2e} ({time.perf_counter() - t0:.0f} s)")
    print(f"camera / direct: {out[True] / out[False]:.2f} (core {_core.__version__})")


if __name__ == "__main__":
    main()
