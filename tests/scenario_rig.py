"""A third-party simulated backend, as a user would write one (docs/plugins.md): not smactl's
`SimBackend`, its own wire on `smactl._core.Plant`, and the optional disturbance hook
`schedule_disturbances`. `PlainRig` is the same without the hook."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from smactl._core import Plant
from smactl.daq.base import ActuatorSample, Sample


class PlainRig:
    """Simulated wires (one `Plant` each), stepped at the last command in `advance`."""

    hardware = False

    def __init__(self, preset: str = "flexinol_90c", seed: int = 7) -> None:
        self.preset, self.seed = preset, seed
        self.plants: dict[str, Plant] = {}
        self.current: dict[str, float] = {}
        self.last: dict[str, dict[str, Any]] = {}
        self.t = 0.0

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        for name in actuators:
            self.plants[name] = Plant(seed=self.seed, preset=self.preset)
            self.current[name] = 0.0
            self.last[name] = self.plants[name].step(0.0, 0.0)

    def read(self) -> Sample:
        acts = {
            n: ActuatorSample(
                t=self.t,
                strain=s["strain"],
                current_a=s["current_a"],
                voltage_v=s["voltage_v"],
                strain_true=s["strain_true"],
            )
            for n, s in self.last.items()
        }
        return Sample(t=self.t, actuators=acts)

    def command(self, currents: Mapping[str, float]) -> None:
        self.current.update({k: v if math.isfinite(v) else 0.0 for k, v in currents.items()})

    def advance(self, dt: float) -> None:
        for n, p in self.plants.items():
            self.last[n] = p.step(self.current[n], dt)
        self.t += dt

    def close(self) -> None:
        self.current = dict.fromkeys(self.current, 0.0)


class PlantRig(PlainRig):
    """`PlainRig` with the disturbance hook: the events are kept (`received`) and scheduled on
    the wire's plant."""

    def __init__(self, preset: str = "flexinol_90c", seed: int = 7) -> None:
        super().__init__(preset, seed)
        self.received: list[tuple[str, list[tuple[float, ...]], list[tuple[float, float]]]] = []

    def schedule_disturbances(
        self,
        actuator: str,
        cooling: Sequence[tuple[float, float, float]],
        load: Sequence[tuple[float, float]],
    ) -> None:
        self.received.append((actuator, list(cooling), list(load)))
        plant = self.plants[actuator]
        for t, factor, fluctuation in cooling:
            plant.schedule_cooling(t, factor, fluctuation)
        for t, delta_n in load:
            plant.schedule_load(t, delta_n)
