"""The staircase (`steps` experiment) closed on camera strain against the same closed on the
simulated wire's direct strain measurement: the ANPMPC on the package's default model, the same
wire and seed, the camera's strain from frames of the synthetic camera (`smactl.daq.camera`,
`source = "synthetic"`) rendered at the wire's true strain and measured; then with the camera
late by `--delays` periods (`delay_s`: each frame shows the wire that long ago, its age given to
the controller as `latency_s`), with the controller's latency compensation on and off.

    python benches/camera_closed_loop.py [--duration 300] [--delays 1,2]
    python benches/camera_closed_loop.py --sweep 5 [--delays 1,2,4,8]

`--sweep N`: the same without the camera's rendering (fast): the sim's direct strain read
`--delays` periods late (each reading the one of that many periods before, its time and
`latency_s` saying so), N wire seeds, compensation on and off; the tracking RMS's mean and
spread over the seeds, to tell the compensation's effect from one run's luck.

Prints the tracking RMS (strain_true against the setpoint, after the 10 s lead-in) of each and
its ratio to the direct strain's, and the RMS of the controller's one-step prediction of the
strain now (`strain_pred`) against the wire's true strain now. The direct strain is the
sim's measurement model (white 4e-4 plus a 1e-4 quantum: docs/plant.md); the camera's has its
own (rendered sensor noise through the centroids). Each camera period renders a 1032 x 250
frame (about 20 ms): 300 s of experiment is 10,000 frames.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from smactl import _core
from smactl.daq.base import DaqBackend, Sample
from smactl.daq.camera import CameraBackend
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.experiments.runs import ACTUATOR, TS, define, strain_range
from smactl.model.files import identified_range, load_model
from smactl.runner import ActuatorSpec, ControlLoop

MODEL = Path(__file__).resolve().parent.parent / "python/smactl/data/default_model.json"


class LateSim:
    """The sim's readings `delay` periods late: each read returns the reading of `delay` reads
    before (the first while there are fewer), its time and `latency_s` its age."""

    def __init__(self, sim: SimBackend, delay: int) -> None:
        self.sim, self.delay, self.hardware = sim, delay, False
        self._seen: deque[Sample] = deque(maxlen=delay + 1)

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Opens the sim."""
        self.sim.open(actuators, sensors)

    def read(self) -> Sample:
        """The sample of `delay` reads ago, with the strain_true of now."""
        now = self.sim.read()
        self._seen.append(now)
        then = self._seen[0]
        late = {
            name: replace(then.actuators[name], strain_true=a.strain_true, latency_s=a.t - then.t)
            for name, a in now.actuators.items()
        }
        return replace(now, actuators=late)

    def command(self, currents: Mapping[str, float]) -> None:
        """To the sim."""
        self.sim.command(currents)

    def advance(self, dt: float) -> None:
        """To the sim."""
        self.sim.advance(dt)

    def close(self) -> None:
        """Closes the sim."""
        self.sim.close()


def run(
    camera: bool, duration: float, delay: int = 0, compensate: bool = True, seed: int = 1
) -> tuple[float, float]:
    """Tracking RMS of one run (after the lead-in) and the RMS of the controller's one-step
    prediction of the strain now against the wire's true strain now; `delay`: the reading's
    latency in periods (the camera's, or the direct strain's)."""
    model = load_model(MODEL)
    lo, hi = identified_range(model)
    settings = json.dumps({"u_min_a": lo, "u_max_a": hi, "latency_compensation": compensate})
    exp = define("steps", lo, hi)
    hot, cold = strain_range(model)
    wire = PlantConfig.of("flexinol_90c").with_drive(model.thermal.input, model.thermal.supply_v)
    sim = SimBackend({ACTUATOR: replace(wire, seed=seed)})
    backend: DaqBackend = sim
    if camera:
        cameras = {ACTUATOR: {"source": "synthetic", "delay_s": delay * TS}}
        backend = CameraBackend(cameras=cameras, backend=sim)
    elif delay:
        backend = LateSim(sim, delay)
    backend.open([ACTUATOR])
    spec = ActuatorSpec(ACTUATOR, model.to_json(), settings, "default", "mpc")
    # A reading is stale after 3 periods; a late one after 3 more than its delay.
    loop = ControlLoop(backend, [spec], TS, stale_after_s=(3 + delay) * TS)
    ahead = len(loop.preview_times(ACTUATOR, 0.0))
    n = round(min(exp.duration_s, duration) / TS)
    targets = [hot + exp.reference(k * TS) * (cold - hot) for k in range(n + ahead)]
    errors, predicted = [], []
    for k in range(n):
        loop.set_setpoint(ACTUATOR, targets[k], targets[k + 1 : k + 1 + ahead])
        out = loop.period()[ACTUATOR]
        if k * TS >= exp.lead_in_s:
            errors.append(sim.plant(ACTUATOR).strain_true - targets[k])
            predicted.append(out["strain_pred"] - out["strain_true"])
        backend.advance(TS)
    backend.close()
    return float(math.sqrt(np.mean(np.square(errors)))), float(
        math.sqrt(np.mean(np.square(predicted)))
    )


def sweep(seeds: int, delays: Sequence[int], duration: float) -> None:
    """The late direct strain over `seeds` wire seeds (see the module's docstring)."""
    print(f"core {_core.__version__}, {duration:g} s of the staircase, seeds 1-{seeds}")
    for delay in [0, *delays]:
        for compensate in (False, True) if delay else (True,):
            runs = [run(False, duration, delay, compensate, s) for s in range(1, seeds + 1)]
            rms, pred = np.array(runs).T
            name = "compensated" if compensate else "uncompensated"
            print(
                f"direct strain {delay} periods late, {name if delay else 'on time'}: tracking "
                f"RMS {rms.mean():.3e} (seeds {rms.min():.3e}-{rms.max():.3e}); one-step "
                f"prediction of now {pred.mean():.3e}",
                flush=True,
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=300.0, help="seconds of the experiment")
    ap.add_argument("--delays", default="1,2", help="the late camera's delays, periods (comma)")
    ap.add_argument("--no-undelayed", action="store_true", help="skip the camera without delay")
    ap.add_argument("--sweep", type=int, default=0, help="N seeds of the late direct strain")
    ap.add_argument("--seed", type=int, default=1, help="the wire's seed (not --sweep)")
    args = ap.parse_args()
    delays = [int(d) for d in args.delays.split(",") if d.strip()]
    if args.sweep:
        sweep(args.sweep, delays, args.duration)
        return
    cases = [("direct strain", False, 0, True), ("camera strain", True, 0, True)]
    if args.no_undelayed:
        cases = cases[:1]
    for d in delays:
        cases += [
            (f"camera {d} periods late, {c}", True, d, c == "compensated")
            for c in ("uncompensated", "compensated")
        ]
    direct = math.nan
    print(f"core {_core.__version__}, {args.duration:g} s of the staircase, seed {args.seed}")
    for name, camera, delay, compensate in cases:
        t0 = time.perf_counter()
        rms, pred = run(camera, args.duration, delay, compensate, args.seed)
        direct = rms if not camera else direct
        print(
            f"{name}: tracking RMS {rms:.3e}, {rms / direct:.2f} x direct; one-step prediction "
            f"of now RMS {pred:.3e} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
