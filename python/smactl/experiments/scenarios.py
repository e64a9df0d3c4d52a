"""Disturbance scenarios as data: the cooling and load profiles an experiment runs under
(docs/experiments.md, "Scenarios").

A scenario is a small TOML/JSON document (or one of `BUILTIN`, by name):

```toml
name = "wave-load"
notes = "cooling +/-30 % over a 17 s period from 5 s; spring +40 MPa from 20 s"

[[cooling]]            # a step: from t_s on, convection x factor (absolute, not cumulative)
t_s = 50.0
factor = 1.2
fluctuation_rms = 0.15 # relative RMS of the plant's slow random fluctuation

[[cooling_wave]]       # factor = mean (1 + amplitude sin(2 pi (t - start_s) / period_s + phase))
start_s = 5.0          # held in steps of step_s; back to 1 at end_s (default: to the run's end)
amplitude = 0.3
period_s = 17.0

[[load]]               # the bias spring's force changed from t_s on (cumulative), given as
t_s = 20.0             # delta_mpa (stress on the wire's cross-section) or stage_n (a stage
delta_mpa = 40.0       # move's force on flexinol_90c's spring, scaled by the wire's spring rate)

[vary]                 # seeded variations (uniform, +/-): none unless given
time_s = 3.0           # every event's time
cooling_factor = 0.1   # relative, on each step's factor and each wave's mean
cooling_amplitude = 0.1  # absolute, on each wave's amplitude
cooling_period = 0.2   # relative, on each wave's period
phase = true           # each wave's phase drawn in [0, 2 pi)
load = 0.25            # relative, on each load step
```

`Scenario.realise(seed, wire, duration_s)` turns it into the plant events a backend is given
(`Disturbances`): the same seed gives the same events; `seed=None` gives the nominal ones.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from smactl import _core
from smactl.config.problems import from_validation
from smactl.daq.sim import read_table

#: The wire stage loads are given on (`stage_n`): its spring rate is the reference.
REFERENCE_WIRE = "flexinol_90c"


class ScenarioError(ValueError):
    """A scenario that cannot be used: the message names the file, the key and the value."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class CoolingStep(_Strict):
    """From `t_s` on, the convective cooling is `factor` times the undisturbed one."""

    t_s: float = Field(ge=0.0, le=1e5, description="When, s after the run's start")
    factor: float = Field(gt=0.0, le=5.0, description="Convection multiplier (1: undisturbed)")
    fluctuation_rms: float = Field(
        0.0, ge=0.0, le=1.0, description="Relative RMS of the slow random fluctuation"
    )


class CoolingWave(_Strict):
    """A cooling factor varying as a sine, held in steps of `step_s`."""

    start_s: float = Field(0.0, ge=0.0, le=1e5, description="When the wave starts, s")
    end_s: float | None = Field(None, gt=0.0, le=1e5, description="When it ends (default: never)")
    mean: float = Field(1.0, gt=0.0, le=5.0, description="Mean convection multiplier")
    amplitude: float = Field(ge=0.0, le=0.9, description="Relative amplitude (0.3: +/-30 %)")
    period_s: float = Field(gt=0.5, le=1e4, description="Period, s")
    phase_deg: float = Field(0.0, ge=-360.0, le=360.0, description="Phase at start_s, degrees")
    step_s: float = Field(0.5, ge=0.03, le=10.0, description="Hold of each value, s")
    fluctuation_rms: float = Field(0.0, ge=0.0, le=1.0, description="As a step's")

    @model_validator(mode="after")
    def _ordered(self) -> CoolingWave:
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s:g}) must be after start_s ({self.start_s:g})")
        if self.step_s > self.period_s / 4:
            raise ValueError(
                f"step_s ({self.step_s:g}) must be at most a quarter of period_s "
                f"({self.period_s:g})"
            )
        return self


class LoadStep(_Strict):
    """From `t_s` on, the bias spring's force changes (cumulative with earlier steps)."""

    t_s: float = Field(ge=0.0, le=1e5, description="When, s after the run's start")
    delta_mpa: float | None = Field(
        None, ge=-300.0, le=300.0, description="Stress change on the wire's cross-section, MPa"
    )
    stage_n: float | None = Field(
        None, ge=-20.0, le=20.0, description="Stage move, as its force on flexinol_90c's spring"
    )

    @model_validator(mode="after")
    def _one(self) -> LoadStep:
        if (self.delta_mpa is None) == (self.stage_n is None):
            raise ValueError("give exactly one of delta_mpa and stage_n")
        return self


class Variation(_Strict):
    """Seeded variations of a scenario, each uniform in +/- its width (0: none)."""

    time_s: float = Field(0.0, ge=0.0, le=60.0, description="Every event's time, s")
    cooling_factor: float = Field(
        0.0, ge=0.0, le=0.5, description="Relative, each step's factor and wave's mean"
    )
    cooling_amplitude: float = Field(0.0, ge=0.0, le=0.5, description="Each wave's amplitude")
    cooling_period: float = Field(0.0, ge=0.0, le=0.9, description="Relative, each period")
    phase: bool = Field(False, description="Each wave's phase drawn in [0, 360) degrees")
    load: float = Field(0.0, ge=0.0, le=1.0, description="Relative, each load step")


class ScenarioSpec(_Strict):
    """A scenario document (see the module docstring)."""

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+-]+$")
    notes: str = ""
    cooling: list[CoolingStep] = Field(default_factory=list)
    cooling_wave: list[CoolingWave] = Field(default_factory=list)
    load: list[LoadStep] = Field(default_factory=list)
    vary: Variation = Field(default_factory=Variation)


@dataclass(frozen=True)
class WireScale:
    """What a scenario's loads need of the wire: its cross-section (for `delta_mpa`) and its
    spring rate beside flexinol_90c's (for `stage_n`: a move's force scales with the rate)."""

    area_m2: float
    spring_rate: float = 1.0
    reference_rate: float = 1.0

    @classmethod
    def of_params(cls, params: Mapping[str, float]) -> WireScale:
        """A simulated plant's, from its parameters (`diameter_m`, `spring_k_n_per_m`)."""
        ref = _core.Plant.preset_params(REFERENCE_WIRE)["spring_k_n_per_m"]
        return cls(math.pi * params["diameter_m"] ** 2 / 4, params["spring_k_n_per_m"], ref)

    @classmethod
    def of_diameter(cls, diameter_m: float) -> WireScale:
        """A wire known by its diameter only (a third-party backend's, from the model): stage
        moves are taken as they are given."""
        return cls(math.pi * diameter_m**2 / 4)


@dataclass(frozen=True)
class Disturbances:
    """A scenario realised for one run: plant events in backend seconds since `open()`.
    `cooling`: `(t, factor, fluctuation_rms)`, each in force until the next; `load`:
    `(t, delta_n)`, cumulative."""

    cooling: tuple[tuple[float, float, float], ...] = ()
    load: tuple[tuple[float, float], ...] = ()

    def __bool__(self) -> bool:
        return bool(self.cooling or self.load)

    def to_json(self) -> dict[str, Any]:
        """As logged with a run (the `scenario.json` attachment's `events`)."""
        return {"cooling": [list(e) for e in self.cooling], "load": [list(e) for e in self.load]}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (`spec`) and where it came from."""

    spec: ScenarioSpec
    source: str = "builtin"

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.spec.name

    @property
    def notes(self) -> str:
        """What it does, in words."""
        return self.spec.notes

    @property
    def varies(self) -> bool:
        """Whether a seed changes its events."""
        return self.spec.vary != Variation()

    def realise(self, seed: int | None, wire: WireScale, duration_s: float) -> Disturbances:
        """The events of one run of `duration_s` on `wire`; `seed` draws the variations
        (`[vary]`; None: the nominal events). Deterministic: the same arguments, the same
        events, on any machine."""
        s, v = self.spec, self.spec.vary
        rng = None if seed is None else np.random.default_rng([seed, zlib.crc32(s.name.encode())])

        def jitter(width: float) -> float:
            return float(rng.uniform(-width, width)) if rng is not None and width > 0 else 0.0

        def when(t: float) -> float:
            return max(0.0, t + jitter(v.time_s))

        cooling: list[tuple[float, float, float]] = []
        for c in s.cooling:
            t = when(c.t_s)
            cooling.append((t, c.factor * (1.0 + jitter(v.cooling_factor)), c.fluctuation_rms))
        for w in s.cooling_wave:
            cooling += _wave(w, when(w.start_s), duration_s, v, rng, jitter)
        load: list[tuple[float, float]] = []
        for step in s.load:
            t, size = when(step.t_s), 1.0 + jitter(v.load)
            if step.delta_mpa is not None:
                load.append((t, step.delta_mpa * 1e6 * wire.area_m2 * size))
            else:
                assert step.stage_n is not None
                # As a stage move was scaled before scenarios (the same operations, the same
                # bits): the force on the reference spring times rate / reference rate.
                n = step.stage_n * size
                load.append((t, n * wire.spring_rate / wire.reference_rate))
        cooling.sort(key=lambda e: e[0])
        load.sort(key=lambda e: e[0])
        return Disturbances(tuple(cooling), tuple(load))

    def describe(self) -> dict[str, Any]:
        """The spec as JSON-ready data (logged with each run)."""
        return {"source": self.source, **self.spec.model_dump()}


def _wave(
    w: CoolingWave,
    start: float,
    duration_s: float,
    v: Variation,
    rng: np.random.Generator | None,
    jitter: Any,
) -> list[tuple[float, float, float]]:
    mean = w.mean * (1.0 + jitter(v.cooling_factor))
    amp = min(0.9, max(0.0, w.amplitude + jitter(v.cooling_amplitude)))
    period = w.period_s * (1.0 + jitter(v.cooling_period))
    phase = math.radians(w.phase_deg)
    if rng is not None and v.phase:
        phase = float(rng.uniform(0.0, 2 * math.pi))
    end = duration_s if w.end_s is None else min(duration_s, start + w.end_s - w.start_s)
    out = []
    k = 0
    while (t := start + k * w.step_s) < end:
        f = mean * (1.0 + amp * math.sin(2 * math.pi * (t - start) / period + phase))
        out.append((t, f, w.fluctuation_rms))
        k += 1
    if w.end_s is not None and end < duration_s:
        out.append((end, 1.0, 0.0))
    return out


#: The scenarios known by name. `tube-stage` is the disturbed sine's own (its numbers before
#: scenarios existed); `wave-load` the kind the thesis's disturbed runs had, randomised.
BUILTIN: dict[str, dict[str, Any]] = {
    "none": {"name": "none", "notes": "no disturbance"},
    "tube-stage": {
        "name": "tube-stage",
        # x1.2 on the mean: at the plant's TUBE_REMOVED_FACTOR (1.6) the wire cannot reach
        # the sine's hot end at 500 mA (steady strain 0.0136 against a setpoint of 0.0096
        # on flexinol_90c), and at x1.3 the oracle's floor is 0.0015, above the thesis's
        # 0.0012: its tracking under the tube removed implies a reachable reference.
        "notes": "tube removed at 50 s (cooling x1.2, fluctuating 15 %); spring pre-tension "
        "+1 N at 90 s, -1 N at 130 s (stage moves, scaled to the wire's spring)",
        "cooling": [{"t_s": 50.0, "factor": 1.2, "fluctuation_rms": 0.15}],
        "load": [{"t_s": 90.0, "stage_n": 1.0}, {"t_s": 130.0, "stage_n": -2.0}],
    },
    "wave-load": {
        "name": "wave-load",
        "notes": "cooling +/-30 % over a 17 s period from 5 s; spring +40 MPa from 20 s; "
        "seeded: times +/-3 s, amplitude +/-0.05, period +/-20 %, phase, load +/-25 %",
        "cooling_wave": [{"start_s": 5.0, "amplitude": 0.3, "period_s": 17.0}],
        "load": [{"t_s": 20.0, "delta_mpa": 40.0}],
        "vary": {
            "time_s": 3.0,
            "cooling_amplitude": 0.05,
            "cooling_period": 0.2,
            "phase": True,
            "load": 0.25,
        },
    },
}


def parse(doc: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """A scenario from a plain mapping; `ScenarioError` names `source`, every bad key and its
    value, and what was expected."""
    try:
        spec = ScenarioSpec.model_validate(dict(doc))
    except ValidationError as e:
        problems = from_validation(e, "", ScenarioSpec)
        raise ScenarioError(
            f"{source}: not a valid scenario: " + "; ".join(str(p) for p in problems)
        ) from None
    return Scenario(spec, source)


def load(spec: str) -> Scenario:
    """A scenario by name (`BUILTIN`) or from a `.toml` / `.json` file."""
    if spec in BUILTIN:
        return parse(BUILTIN[spec], "builtin")
    path = Path(spec)
    if not path.is_file():
        raise ScenarioError(
            f"scenario {spec!r}: neither a built-in one ({', '.join(BUILTIN)}) nor a file"
        )
    try:
        doc = read_table(path, "scenario", "a table (TOML) or an object (JSON)")
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    return parse(doc, str(path))
