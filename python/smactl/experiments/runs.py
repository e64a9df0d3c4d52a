"""The thesis's experiments (sections 2.7.2 and 2.9) as closed- and open-loop runs on the
simulated wire, logged to MCAP: what `smactl sim` runs one at a time and `smactl demo` runs all.

Setpoints are fractions of the identified model's strain range (its major loop, cold to hot),
so the same experiments fit any wire. Each run is deterministic for a given seed.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.config.settings import merged_patch
from smactl.daq.base import DaqBackend, describe
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.experiments import scenarios
from smactl.experiments.scenarios import Disturbances, Scenario, WireScale
from smactl.mcaplog import LogAttachment, McapLogger, run_metadata
from smactl.model import identified_range
from smactl.runner import ActuatorSpec, ControlLoop

ACTUATOR = "wire"
TS = 0.03

#: Experiment names, in the order `smactl demo` runs them.
CLOSED_LOOP = ("steps", "sine-0.05hz", "sine-0.1hz", "sine-0.05hz-disturbed")
OPEN_LOOP = ("open-loop-random",)
EXPERIMENTS = OPEN_LOOP + CLOSED_LOOP
#: Settings of the open-loop runs under any patch: no temperature correction or convection
#: learning from the measured strain, so the NPM runs on the thermal model's estimate alone (the
#: ANPM still adapts to the strain: "one step ahead with strain feedback").
OPEN_LOOP_PATCH = {"temperature_gain": 0.0, "convection_gain": 0.0}
#: Controller names as they appear in log file names, and the controller mode each runs.
CONTROLLERS = {"anpmpc": "mpc", "pid": "pid"}
#: The physical floor: a minimum-time bang-bang controller that reads the simulated wire's true
#: strain (no sensor noise, no model) and switches between the current limits every period.
#: No controller limited to the same currents and period can do much better, so its figures
#: say how much of an error is the wire's and how much the controller's (docs/mpc.md).
ORACLE = "oracle"


@dataclass(frozen=True)
class Experiment:
    """One run: a reference (a fraction of the strain range, or a current) per time, its
    length, a lead-in excluded from the figures, and the disturbance scenario it runs under
    by default (a name of `scenarios.BUILTIN`; `run(..., scenario=...)` takes another)."""

    name: str
    duration_s: float
    reference: Callable[[float], float]
    open_loop: bool = False
    lead_in_s: float = 0.0
    scenario: str = "none"
    steps: bool = False
    notes: str = ""
    #: `(t, label)` marks logged as `/events` code `segment` (the report splits runs there).
    segments: tuple[tuple[float, str], ...] = ()

    @property
    def disturbances(self) -> Disturbances:
        """The default scenario's nominal events on the reference wire (flexinol_90c)."""
        ref = _core.Plant.preset_params(scenarios.REFERENCE_WIRE)
        return scenarios.load(self.scenario).realise(
            None, WireScale.of_params(ref), self.duration_s
        )

    @property
    def cooling(self) -> tuple[tuple[float, float, float], ...]:
        """`(t, factor, fluctuation_rms)` of `disturbances`."""
        return self.disturbances.cooling

    @property
    def load(self) -> tuple[tuple[float, float], ...]:
        """`(t, delta_n)` of `disturbances`."""
        return self.disturbances.load


def _piecewise(levels: Sequence[tuple[float, float]]) -> Callable[[float], float]:
    """Each `(level, hold_s)` in turn; the last level after the end."""
    ends = np.cumsum([hold for _, hold in levels])
    values = [level for level, _ in levels]

    def f(t: float) -> float:
        return values[min(int(np.searchsorted(ends, t, side="right")), len(values) - 1)]

    return f


#: The steps: a staircase over the whole range and back in 10 % steps, held 40 s each (the
#: thesis's "step references over the entire range of operation", section 2.9, the run its RMS
#: is compared with), then jumps across the range both ways (30-80 % of it), 25 s each.
STAIRCASE = (*(k / 10 for k in range(1, 10)), *(k / 10 for k in range(8, 0, -1)))
STAIR_HOLD_S = 40.0
JUMPS = (0.5, 0.2, 0.8, 0.35, 0.65, 0.1, 0.9, 0.5)
JUMP_HOLD_S = 25.0


def _sine(offset: float, amplitude: float, hz: float, lead_in: float) -> Callable[[float], float]:
    def f(t: float) -> float:
        return offset + amplitude * math.sin(2 * math.pi * hz * max(0.0, t - lead_in))

    return f


def _sines(
    offsets: list[float], amplitude: float, hz: float, each_s: float, lead_in: float
) -> Callable[[float], float]:
    def f(t: float) -> float:
        if t < lead_in:
            return offsets[0]
        k = min(int((t - lead_in) // each_s), len(offsets) - 1)
        return offsets[k] + amplitude * math.sin(2 * math.pi * hz * (t - lead_in - k * each_s))

    return f


def random_ramps(
    rates_a_per_s: list[float], each_s: float, i_min: float, i_max: float, seed: int
) -> tuple[Callable[[float], float], list[float]]:
    """Random currents at the given ramp rates (thesis Fig. 2.12): from each random target to
    the next at `rate`, about `each_s` seconds per rate. Returns current (A) against time, and
    the time each rate starts."""
    rng = np.random.default_rng(seed)
    knots_t, knots_u = [0.0], [i_min]
    t = 0.0
    starts = []
    for rate in rates_a_per_s:
        starts.append(t)
        end = t + each_s
        while t < end:
            target = float(rng.uniform(i_min, i_max))
            dt = abs(target - knots_u[-1]) / rate
            t += dt
            knots_t.append(t)
            knots_u.append(target)
            hold = float(rng.uniform(0.0, 3.0))
            t += hold
            knots_t.append(t)
            knots_u.append(target)
    kt, ku = np.asarray(knots_t), np.asarray(knots_u)
    return (lambda x: float(np.interp(x, kt, ku))), starts


def define(name: str, i_min: float = 0.15, i_max: float = 0.5, seed: int = 1) -> Experiment:
    """The experiment called `name` (see `EXPERIMENTS`)."""
    if name == "open-loop-random":
        rates = [0.005, 0.010, 0.020]
        fn, starts = random_ramps(rates, 150.0, i_min, i_max, seed)
        marks = tuple((t, f"{r * 1e3:g} mA/s") for t, r in zip(starts, rates, strict=True))
        return Experiment(
            name,
            460.0,
            fn,
            open_loop=True,
            segments=marks,
            notes="random currents at 5, 10 and 20 mA/s, about 150 s each",
        )
    if name == "steps":
        levels = [(v, STAIR_HOLD_S) for v in STAIRCASE] + [(v, JUMP_HOLD_S) for v in JUMPS]
        jumps_at = STAIR_HOLD_S * len(STAIRCASE)
        return Experiment(
            name,
            sum(hold for _, hold in levels),
            _piecewise(levels),
            steps=True,
            # The first 10 s are the wire reaching the first level from cold, as in the sines:
            # a start-up, not a step response.
            lead_in_s=10.0,
            segments=((10.0, "staircase"), (jumps_at, "jumps")),
            notes=f"a staircase over the range and back in 10 % steps, {STAIR_HOLD_S:g} s "
            f"each, then jumps across the range both ways, {JUMP_HOLD_S:g} s each (the first "
            "10 s, the start from cold, left out)",
        )
    if name == "sine-0.05hz":
        return Experiment(
            name,
            130.0,
            _sine(0.5, 0.35, 0.05, 10.0),
            lead_in_s=10.0,
            notes="0.05 Hz sine, 70 % of the range, 6 periods",
        )
    if name == "sine-0.1hz":
        return Experiment(
            name,
            130.0,
            _sines([0.3, 0.5, 0.7], 0.15, 0.1, 40.0, 10.0),
            lead_in_s=10.0,
            notes="0.1 Hz sines at offsets 30, 50, 70 %",
        )
    if name == "sine-0.05hz-disturbed":
        # The 0.05 Hz sine, longer, under the disturbances.
        return replace(
            define("sine-0.05hz"),
            name=name,
            duration_s=170.0,
            # The tube removed (x1.2) and the stage moved: `scenarios.BUILTIN["tube-stage"]`.
            scenario="tube-stage",
            notes="tube removed at 50 s (cooling x1.2, fluctuating 15 %); spring "
            "pre-tension +1 N at 90 s, -1 N at 130 s (stage moves, scaled to the wire's spring)",
        )
    raise ValueError(f"unknown experiment {name!r}; expected one of {', '.join(EXPERIMENTS)}")


def stage_loads(
    load: Sequence[tuple[float, float]], plant: str | PlantConfig
) -> tuple[tuple[float, float], ...]:
    """An experiment's load changes on `plant` (a preset or a `PlantConfig`): they are moves of
    the bias spring's stage, given as the force change they make on `flexinol_90c`'s spring, so
    on another wire the same move changes the force in proportion to its spring's rate (the
    thin wire's spring is scaled with its cross-section: same stress, same disturbance)."""
    scale = WireScale.of_params(PlantConfig.of(plant).effective_params())
    return tuple((t, dn * scale.spring_rate / scale.reference_rate) for t, dn in load)


def strain_range(model: _core.Model) -> tuple[float, float]:
    """(hot, cold) strain of the model's major loop: the range the setpoints are drawn in."""
    npm = model.npm()
    tables = npm.tables()
    lo_t, hi_t = tables["foa"][0][0], tables["foa"][0][-1]
    npm.reset(lo_t)
    cold = npm.step(lo_t)
    hot = npm.step(hi_t)
    return hot, cold


@dataclass
class RunResult:
    """Where a run's log went and what it took."""

    path: Path
    experiment: str
    controller: str
    samples: int
    wall_s: float
    dropped: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def lossless(logger: McapLogger) -> Callable[[str, Mapping[str, Any]], None]:
    """A log function that waits for room instead of dropping: batch runs must keep every
    sample (the daemon's real-time loop uses `logger.log`, which never waits)."""

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        while not logger.log(topic, msg):
            if logger.error:
                raise OSError(f"log writer failed: {logger.error}")
            time.sleep(0.0005)

    return log


def run(
    name: str,
    controller: str,
    model: _core.Model,
    out: str | Path,
    *,
    plant: str | PlantConfig = "flexinol_90c",
    seed: int = 1,
    preset: str = "default",
    settings_json: str | None = None,
    i_range: tuple[float, float] | None = None,
    duration_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    scenario: str | Scenario | None = None,
    backend: DaqBackend | None = None,
) -> RunResult:
    """Runs one experiment with one controller on a fresh simulated wire (`plant`: a preset
    name or a `PlantConfig`; its seed and disturbances are the run's), as fast as the CPU
    allows, logging to `out` (MCAP). `controller` is `anpmpc`, `pid`, `oracle` (the physical
    floor, see `ORACLE`) or `none` (open loop). The currents stay in `i_range` (default: the
    range the model was identified over, else the controller preset's limits), which becomes
    the controller's `u_min_a` / `u_max_a` unless `settings_json` sets them. In open loop the
    strain-driven temperature correction and convection multiplier are off unless
    `settings_json` sets them (`OPEN_LOOP_PATCH`): the NPM's figure is then the model's alone,
    with no measured strain in it, as the thesis's open-loop figure is. `duration_s`: stop
    earlier than the experiment's own length (the first seconds of it).

    `scenario`: the disturbances (a `Scenario`, a built-in name or a scenario file; default
    the experiment's own), realised with `seed`. `backend`: another simulated backend
    (`hardware` False, not yet opened, its actuator called `ACTUATOR`) instead of the `sim`
    one on `plant`; the scenario reaches it through its optional `schedule_disturbances`
    (docs/plugins.md), and the oracle reads its samples' `strain_true`."""
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s = {duration_s!r}: must be a positive number of seconds")
    defaults = dict(OPEN_LOOP_PATCH) if name in OPEN_LOOP else {}
    settings_json = _with_range(settings_json, i_range or identified_range(model), defaults)
    settings = json.loads(_core.controller_settings(preset, settings_json))
    lo_a, hi_a = settings["u_min_a"], settings["u_max_a"]
    exp = define(name, lo_a, hi_a, seed=seed)
    want = "none" if exp.open_loop else f"{', '.join(CONTROLLERS)} or {ORACLE}"
    if exp.open_loop != (controller == "none"):
        raise ValueError(f"experiment {name!r} runs with controller {want}, not {controller!r}")
    oracle = controller == ORACLE
    if not (exp.open_loop or oracle or controller in CONTROLLERS):
        raise ValueError(f"unknown controller {controller!r}; expected one of {want}")
    scen = _scenario(scenario, exp)
    hot, cold = strain_range(model)
    n = round(min(exp.duration_s, duration_s or math.inf) / TS)
    if backend is None:
        # The wire's driver is the model's input unless the plant names its own.
        wire = PlantConfig.of(plant).with_drive(model.thermal.input, model.thermal.supply_v)
        dist = scen.realise(seed, WireScale.of_params(wire.effective_params()), n * TS)
        backend = SimBackend({ACTUATOR: replace(wire, seed=seed)})
        plant_text = wire.describe()
    else:
        if backend.hardware:
            raise ValueError(f"backend {describe(backend)} is hardware: experiments simulate")
        dist = scen.realise(seed, WireScale.of_diameter(model.thermal.diameter_m), n * TS)
        plant_text = describe(backend)
    mode = "open-loop" if exp.open_loop or oracle else CONTROLLERS[controller]
    meta = run_metadata(
        "sim",
        experiment=name,
        controller=controller,
        plant=plant_text,
        seed=seed,
        controller_preset=preset,
        notes=exp.notes,
        lead_in_s=exp.lead_in_s,
        strain_hot=hot,
        strain_cold=cold,
        scenario=scen.name,
    )
    scenario_doc = {"scenario": scen.describe(), "seed": seed, "events": dist.to_json()}
    attachments = [
        LogAttachment("model.json", model.to_json().encode(), "application/json"),
        LogAttachment("controller.json", json.dumps(settings).encode(), "application/json"),
        LogAttachment("scenario.json", json.dumps(scenario_doc).encode(), "application/json"),
    ]
    logger = McapLogger(out, run=meta, attachments=attachments, queue_size=1 << 16)
    start = time.perf_counter()
    try:
        backend.open([ACTUATOR])
        apply_disturbances(backend, ACTUATOR, dist, scen.name)
        log = lossless(logger)
        loop = ControlLoop(
            backend, [ActuatorSpec(ACTUATOR, model.to_json(), settings_json, preset, mode)], TS, log
        )
        marks = list(exp.segments)
        # The reference on the periods' grid, once: the preview of period k is then exactly
        # the setpoints periods k+1, k+2, ... will be given.
        ahead_n = len(loop.preview_times(ACTUATOR, 0.0))
        refs = [exp.reference(k * TS) for k in range(n + ahead_n)]
        targets = [hot + r * (cold - hot) for r in refs]
        for k in range(n):
            t = k * TS
            while marks and marks[0][0] <= t + 1e-9:
                log(
                    "/events",
                    {
                        "t": t,
                        "level": "info",
                        "code": "segment",
                        "message": marks.pop(0)[1],
                        "actuator": ACTUATOR,
                    },
                )
            if exp.open_loop:
                loop.set_open_loop(ACTUATOR, min(max(refs[k], lo_a), hi_a))
            else:
                setpoint = targets[k]
                # The reference is known ahead: the MPC gets it over its horizon, as (2.37)'s
                # yd(k+j) (the PID and the oracle are given it too and ignore it).
                loop.set_setpoint(ACTUATOR, setpoint, targets[k + 1 : k + 1 + ahead_n])
                if oracle:
                    # Hot wires are short: too long -> heat.
                    too_long = _true_strain(backend) > setpoint
                    loop.set_open_loop(ACTUATOR, hi_a if too_long else lo_a)
            loop.period()
            backend.advance(TS)
            if progress:
                progress(k + 1, n)
    finally:
        backend.close()
        stats = logger.close()
    return RunResult(
        Path(out), name, controller, n, time.perf_counter() - start, int(stats.get("dropped", 0))
    )


#: The optional method of a simulated backend that takes a scenario's events (docs/plugins.md).
DISTURBANCE_HOOK = "schedule_disturbances"


def apply_disturbances(
    backend: DaqBackend, actuator: str, dist: Disturbances, scenario: str = "the scenario"
) -> None:
    """Hands `dist` to the opened `backend` through its optional `schedule_disturbances(
    actuator, cooling, load)`; a backend without it runs undisturbed scenarios only (else
    `ValueError`, naming the backend and the scenario)."""
    if not dist:
        return
    hook = getattr(backend, DISTURBANCE_HOOK, None)
    if not callable(hook):
        raise ValueError(
            f"backend {describe(backend)} has no {DISTURBANCE_HOOK}(actuator, cooling, load) "
            f"method: it cannot run scenario {scenario!r} (docs/plugins.md, 'Disturbances')"
        )
    hook(actuator, dist.cooling, dist.load)


def _scenario(scenario: str | Scenario | None, exp: Experiment) -> Scenario:
    """The run's scenario: the given one, by name or file, else the experiment's own."""
    if isinstance(scenario, Scenario):
        return scenario
    return scenarios.load(scenario if scenario is not None else exp.scenario)


def _true_strain(backend: DaqBackend) -> float:
    """The simulated wire's true strain now (what the oracle reads)."""
    if isinstance(backend, SimBackend):
        return backend.plant(ACTUATOR).strain_true
    value = backend.read().actuators[ACTUATOR].strain_true
    if not math.isfinite(value):
        raise ValueError(
            f"backend {describe(backend)}: the oracle needs the true strain of a simulated "
            f"wire (`strain_true` of its samples), got {value!r}"
        )
    return value


def _with_range(
    settings_json: str | None,
    i_range: tuple[float, float] | None,
    defaults: Mapping[str, Any] | None = None,
) -> str | None:
    """The settings patch with `u_min_a` / `u_max_a` from `i_range`, and `defaults`, where it
    does not set them."""
    extra = dict(defaults or {})
    if i_range is not None:
        extra |= {"u_min_a": i_range[0], "u_max_a": i_range[1]}
    return merged_patch(extra, settings_json)


def log_name(experiment: str, controller: str) -> str:
    """`EXPERIMENT--CONTROLLER.mcap`, as SPEC section 9 names the demo's logs."""
    return f"{experiment}--{controller}.mcap"
