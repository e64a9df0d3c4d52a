"""`sim`: the simulated SMA wire of SPEC section 3 (`smactl._core.Plant`) as a DAQ backend.

One plant per actuator, each with its own preset, parameter overrides, seed and disturbance
schedule. Two clocks:

- simulated (default, `hardware = False`): time moves only through `advance(dt)`, which steps
  every plant by `dt` at its last commanded current (zero-order hold), so identification,
  `smactl sim` and `smactl demo` run as fast as the CPU allows;
- real time (`realtime=True`, `hardware = True`): the plants follow a monotonic clock; every
  `read()` and `command()` first integrates the time elapsed since the last one at the current
  then in force, so the daemon paces it like hardware.

Sensor channels are simulated sensorized shafts (`smactl.daq.shaft.ShaftSimulator`, thesis
section 3.3): one per `[[sensor]]`, each with its own shaft parameters, seed, scripted tip load
and warm-up state (`SensorPlantConfig`). Their bridge samples are produced at the shaft's rate
(250 Hz) on the same clock as the plants, in both modes, and `read()` returns every sample since
the previous read. The samples carry the reference F/T sensor's force (`reference_n`).

A non-finite command reaches the plant, which treats it as 0 A and flags it; the flags are
counted in `input_faults`.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
import zlib
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from smactl._core import Plant, SmactlError
from smactl.daq.base import ActuatorSample, BridgeSample, DaqError, Sample

if TYPE_CHECKING:
    from smactl.daq.shaft import Loads, ShaftSimulator

_SEED_MIX = 0x9E3779B97F4A7C15
_U64 = (1 << 64) - 1
_T = TypeVar("_T")


def _check_keys(cls: type[Any], m: Mapping[str, Any], owner: str, what: str) -> None:
    """Refuses the keys of a config table `m` that are not fields of the dataclass `cls`."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(m) - known)
    if unknown:
        raise DaqError(
            f"sim: {owner}: unknown {what} setting(s) {unknown}, expected some of {sorted(known)}"
        )


def _or_none(m: Mapping[str, Any], key: str, convert: Callable[[Any], _T]) -> _T | None:
    """`convert(m[key])`, or None when the key is missing or None."""
    value = m.get(key)
    return None if value is None else convert(value)


@dataclass(frozen=True)
class PlantConfig:
    """How to build one actuator's plant.

    `preset` is one of `Plant.presets()`; `params` overrides single fields of it; `seed` fixes
    the noise (default: derived from the backend's seed and the actuator's name); `cooling`
    holds `(t, factor)` or `(t, factor, fluctuation_rms)` events, `load` holds `(t, delta_n)`
    events, in plant seconds. `input` is the wire's driver, what a command is: "current" (A,
    the default), "voltage" (V), "pwm" (a duty 0..1 of `supply_v`, averaged over each step) or
    "power" (W); None where the caller decides (`smactl sim` takes the model's).
    `supply_sag` (pwm only): the supply falls by this share of itself per unit of duty under
    load, `supply_v (1 - supply_sag D)`, and the sample reports it as `supply_v` (a driver that
    measures its supply); 0, the default: an ideal supply, not reported.
    """

    preset: str = "flexinol_90c"
    params: Mapping[str, float] | None = None
    seed: int | None = None
    cooling: Sequence[tuple[float, ...]] = ()
    load: Sequence[tuple[float, float]] = ()
    input: str | None = None
    supply_v: float = 0.0
    supply_sag: float = 0.0

    @classmethod
    def from_mapping(cls, name: str, m: Mapping[str, Any]) -> PlantConfig:
        """From a plain mapping (a config file table); unknown keys are errors."""
        _check_keys(cls, m, f"actuator '{name}'", "plant")
        return cls(
            preset=str(m.get("preset", "flexinol_90c")),
            params=_or_none(m, "params", dict),
            seed=_or_none(m, "seed", int),
            cooling=tuple(tuple(float(x) for x in e) for e in m.get("cooling", ())),
            load=tuple((float(t), float(d)) for t, d in m.get("load", ())),
            input=_or_none(m, "input", str),
            supply_v=float(m.get("supply_v", 0.0)),
            supply_sag=float(m.get("supply_sag", 0.0)),
        )

    def drive(self) -> tuple[str, float]:
        """`(input, supply_v)` of the plant's driver (current unless `input` says)."""
        kind = self.input or "current"
        return kind, self.supply_v if kind == "pwm" else 0.0

    def with_drive(self, kind: str, supply_v: float) -> PlantConfig:
        """This wire with a driver where it names none (`input` None); as it is otherwise."""
        return self if self.input is not None else replace(self, input=kind, supply_v=supply_v)

    @classmethod
    def of(cls, plant: str | PlantConfig) -> PlantConfig:
        """`plant` itself, or the preset it names."""
        return cls(preset=plant) if isinstance(plant, str) else plant

    def effective_params(self) -> dict[str, float]:
        """The plant's parameters: the preset's with `params` laid over them (validated by
        building the plant; a bad preset or value raises `DaqError` naming it)."""
        try:
            plant = Plant(params=dict(self.params) if self.params else None, preset=self.preset)
            plant.step(0.0, 0.0, *self.drive())
            return plant.params()
        except SmactlError as e:
            raise DaqError(f"sim: plant {self.describe()}: {e}") from e

    def info(self, key: str = "preset") -> dict[str, Any]:
        """The preset under `key` and the changed `params` (when any), for a provenance."""
        return {key: self.preset, **({"params": dict(self.params)} if self.params else {})}

    def describe(self) -> str:
        """The preset, and the parameters changed from it: `flexinol_90c (diameter_m=0.0002)`."""
        drive = ""
        if self.input not in (None, "current"):
            kind, supply = self.drive()
            drive = f", {kind} of {supply:g} V" if kind == "pwm" else f", {kind} input"
        if not self.params:
            return self.preset + (f" ({drive[2:]})" if drive else "")
        changed = ", ".join(f"{k}={v:g}" for k, v in sorted(self.params.items()))
        return f"{self.preset} ({changed}{drive})"


def load_plant(spec: str) -> PlantConfig:
    """A simulated wire from the command line: a preset name (`Plant.presets()`), or a JSON or
    TOML file holding a `preset` (default flexinol_90c) and the `params` that differ from it,
    as a `[daq.options.plants.NAME]` table does (docs/plant.md). The seed and the
    disturbances come from elsewhere (`--seed`, the experiment), so the file may not set them.
    Validated here: a bad file, key, name or value raises `DaqError` naming it."""
    if spec in Plant.presets():
        return PlantConfig(preset=spec)
    path = Path(spec)
    if not path.is_file():
        raise DaqError(
            f"{spec!r}: neither a plant preset ({', '.join(Plant.presets())}) nor a file"
        )
    doc = _read_plant_file(path)
    preset, params = doc.get("preset", "flexinol_90c"), doc.get("params", {})
    kind, supply = doc.get("input"), doc.get("supply_v", 0.0)
    sag = doc.get("supply_sag", 0.0)
    if not (_is_number(sag) and 0.0 <= sag < 1.0):
        raise DaqError(f"{path}: `supply_sag` is a share of the supply per unit duty, 0 to 1")
    if kind is not None and not isinstance(kind, str):
        raise DaqError(f"{path}: `input` is current, voltage, pwm or power, got {kind!r}")
    if not _is_number(supply):
        raise DaqError(f"{path}: `supply_v` is a number of volts, got {supply!r}")
    if not isinstance(preset, str):
        raise DaqError(f"{path}: `preset` is a preset name, got {preset!r}")
    if not isinstance(params, dict) or not all(_is_number(v) for v in params.values()):
        raise DaqError(f"{path}: `params` maps parameter names to numbers, got {params!r}")
    config = PlantConfig(
        preset=preset,
        params={k: float(v) for k, v in params.items()},
        input=kind,
        supply_v=float(supply),
        supply_sag=float(sag),
    )
    try:
        config.effective_params()
    except DaqError as e:
        raise DaqError(f"{path}: {e}") from e
    return config


def read_table(path: Path, what: str, holds: str) -> dict[str, Any]:
    """The table in a `.toml` file (TOML) or any other (JSON), e.g. a plant file or a
    scenario: `ValueError` `PATH: cannot read the WHAT: why` or `PATH: a WHAT holds HOLDS`."""
    try:
        text = path.read_text(encoding="utf-8")
        doc = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path}: cannot read the {what}: {e}") from e
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: a {what} holds {holds}")
    return doc


def _read_plant_file(path: Path) -> dict[str, Any]:
    try:
        doc = read_table(path, "plant file", "an object with `preset` and `params`")
    except ValueError as e:
        raise DaqError(str(e)) from e
    extra = sorted(set(doc) - {"preset", "params", "input", "supply_v", "supply_sag"})
    if extra:
        raise DaqError(
            f"{path}: unknown key(s) {extra}; a plant file holds `preset`, `params`, `input`, "
            "`supply_v` and `supply_sag` only "
            "(the seed is --seed, the disturbances are the experiment's)"
        )
    return doc


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class SimPlantOptions(BaseModel):
    """One actuator's plant in `[daq.options]` (see `PlantConfig`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    preset: str = Field("flexinol_90c", description="One of smactl._core.Plant.presets()")
    params: dict[str, float] | None = Field(
        None, description="Single plant parameters overriding the preset (docs/plant.md)"
    )
    seed: int | None = Field(None, ge=0, lt=1 << 64, description="Noise seed of this plant")
    cooling: list[tuple[float, float] | tuple[float, float, float]] = Field(
        default_factory=list, description="(t, factor[, fluctuation_rms]) cooling events"
    )
    load: list[tuple[float, float]] = Field(
        default_factory=list, description="(t, delta_n) spring pre-tension changes"
    )
    input: Literal["current", "voltage", "pwm", "power"] | None = Field(
        None,
        description="The wire's driver (what a command is): current (A, default), voltage (V), "
        "pwm (a duty of supply_v) or power (W); it must be the actuator's input",
    )
    supply_v: float = Field(0.0, ge=0.0, le=100.0, description="Supply of a pwm driver (V)")
    supply_sag: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="pwm: the supply's fall per unit duty under load, reported as supply_v",
    )


#: The scripted tip loads of a simulated shaft, besides a constant `[fx_n, fy_n]`.
SENSOR_LOADS = ("none", "random_hand", "hung_weights")


@dataclass(frozen=True)
class SensorPlantConfig:
    """How to build one sensor channel's simulated shaft.

    `params` overrides single fields of `ShaftParams` (lists for its tuple fields); `seed` draws
    this power-up's noise (default: derived from the backend's seed and the sensor's name);
    `load` is the tip load: `"none"`, `"random_hand"` (band-limited hand forces of `rms_n` per
    axis, new every 60 s), `"hung_weights"` (`masses_kg` hung in turn along `direction_deg`,
    repeated), or a constant `(fx_n, fy_n)`; it acts `lever_m` distal to the tip reference
    (the moment the sections see, which (3.5) cancels) and starts `load_start_s` after
    `open()` (no load before). `t_on_s`: how long the bridge excitation had been on at `open()`
    (0: a cold switch-on, the Joule-heating warm-up drift starts then; 1200: warm).
    """

    params: Mapping[str, Any] | None = None
    seed: int | None = None
    load: str | tuple[float, float] = "none"
    lever_m: float = 0.0
    load_start_s: float = 0.0
    rms_n: float = 0.8
    masses_kg: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    direction_deg: float = -90.0
    t_on_s: float = 0.0

    @classmethod
    def from_mapping(cls, name: str, m: Mapping[str, Any]) -> SensorPlantConfig:
        """From a plain mapping (a config file table); unknown keys are errors."""
        _check_keys(cls, m, f"sensor '{name}'", "shaft")
        load = m.get("load", "none")
        if not isinstance(load, str):
            load = tuple(float(x) for x in load)
        d = cls()
        return cls(
            params=_or_none(m, "params", dict),
            seed=_or_none(m, "seed", int),
            load=load,
            lever_m=float(m.get("lever_m", d.lever_m)),
            load_start_s=float(m.get("load_start_s", d.load_start_s)),
            rms_n=float(m.get("rms_n", d.rms_n)),
            masses_kg=tuple(float(x) for x in m.get("masses_kg", d.masses_kg)),
            direction_deg=float(m.get("direction_deg", d.direction_deg)),
            t_on_s=float(m.get("t_on_s", d.t_on_s)),
        )


class SimSensorOptions(BaseModel):
    """One sensor channel's simulated shaft in `[daq.options.sensors.NAME]` (see
    `SensorPlantConfig`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    params: dict[str, float | int | list[float]] | None = Field(
        None, description="ShaftParams fields overriding the defaults (docs/sensing.md)"
    )
    seed: int | None = Field(None, ge=0, lt=1 << 64, description="Noise seed of this shaft")
    load: Literal["none", "random_hand", "hung_weights"] | tuple[float, float] = Field(
        "none", description='"none", "random_hand", "hung_weights" or a constant [fx_n, fy_n]'
    )
    lever_m: float = Field(0.0, description="Point of action distal to the tip reference, m")
    load_start_s: float = Field(0.0, ge=0.0, description="The load starts this long after open")
    rms_n: float = Field(0.8, ge=0.0, description="random_hand: RMS force per axis, N")
    masses_kg: list[float] = Field(
        default_factory=lambda: [0.0, 0.05, 0.1, 0.2],
        description="hung_weights: the masses, hung in turn (3.5 s each)",
    )
    direction_deg: float = Field(-90.0, description="hung_weights: direction of gravity")
    t_on_s: float = Field(
        0.0, ge=0.0, description="Excitation already on this long at open (0: cold switch-on)"
    )


class SimOptions(BaseModel):
    """`[daq.options]` of the `sim` backend."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    plants: dict[str, SimPlantOptions] = Field(
        default_factory=dict, description="Actuator name -> its plant"
    )
    sensors: dict[str, SimSensorOptions] = Field(
        default_factory=dict,
        description="Sensor name -> its simulated shaft (unlisted sensors: defaults, no load)",
    )
    max_bridge_samples: int = Field(
        4096, ge=1, description="Bridge samples kept per sensor between reads (oldest dropped)"
    )
    seed: int = Field(
        0, ge=0, lt=1 << 64, description="Seed the actuators' and shafts' seeds derive from"
    )
    realtime: bool = Field(False, description="Follow the wall clock (hardware = true)")
    default: SimPlantOptions | None = Field(None, description="Plant of unlisted actuators")


@dataclass
class _Actuator:
    plant: Plant
    #: The driver: `(input, supply_v)` of `Plant.step`.
    drive: tuple[str, float] = ("current", 0.0)
    #: The last command, in the driver's unit (A for a current).
    command_a: float = 0.0
    #: `PlantConfig.supply_sag` (a pwm driver whose supply falls under load, reported).
    supply_sag: float = 0.0
    last: dict[str, Any] = field(default_factory=dict)
    input_faults: int = 0

    def reported_supply(self) -> float:
        """What the driver reports of its supply: nan for an ideal one (`supply_sag` 0)."""
        return self.supply() if self.supply_sag > 0.0 else math.nan

    def supply(self) -> float:
        """The supply the driver switches under the present duty (see `PlantConfig`)."""
        kind, vs = self.drive
        if self.supply_sag <= 0.0 or kind != "pwm":
            return vs
        d = self.command_a if math.isfinite(self.command_a) else 0.0
        return vs * (1.0 - self.supply_sag * min(max(d, 0.0), 1.0))


class _LoadScript:
    """The tip loads of a shaft, sample by sample: a script repeated (or renewed) forever."""

    def __init__(self, cfg: SensorPlantConfig, sample_hz: float, seed: int) -> None:
        from smactl.daq import shaft

        self._shaft = shaft
        self.cfg, self.fs = cfg, sample_hz
        self.rng = np.random.default_rng([seed, 0x5EED])
        self.k = 0  # samples taken so far
        self.lead = round(cfg.load_start_s * sample_hz)
        self.block = self._next_block()
        self.pos = 0

    def _next_block(self) -> Loads:
        sh, c, fs = self._shaft, self.cfg, self.fs
        if isinstance(c.load, tuple):
            out = sh.no_load(1.0, fs)
            out.force_n[:] = c.load
            out.applied_n[:] = c.load
            out.phase[:] = "constant"
        elif c.load == "random_hand":
            out = sh.random_hand(60.0, self.rng, fs, rms_n=c.rms_n, lever_m=(0.0, 0.0))
        elif c.load == "hung_weights":
            o = sh.TipOrientation(c.direction_deg, 0.0)
            out = sh.hung_weights(c.masses_kg, [o], fs, rng=self.rng)
        else:
            out = sh.no_load(1.0, fs)
        out.moment_nm = c.lever_m * out.force_n + (
            out.moment_nm if c.load == "random_hand" else 0.0
        )
        return cast("Loads", out)

    def take(self, n: int) -> Loads:
        """The loads of the next `n` samples."""
        sh = self._shaft
        parts = []
        if self.k < self.lead:
            m = min(n, self.lead - self.k)
            parts.append(sh.no_load(m / self.fs, self.fs))
            self.k += m
            n -= m
        while n > 0:
            m = min(n, len(self.block) - self.pos)
            parts.append(_rows(self.block, self.pos, self.pos + m))
            self.pos += m
            self.k += m
            n -= m
            if self.pos >= len(self.block):
                self.block, self.pos = self._next_block(), 0
        loads: Loads = sh.Loads.concat(parts) if parts else sh.no_load(0.0, self.fs)
        return loads


def _rows(loads: Loads, a: int, b: int) -> Loads:
    return type(loads)(*(getattr(loads, f)[a:b] for f in type(loads).__dataclass_fields__))


@dataclass
class _Sensor:
    shaft: ShaftSimulator
    script: _LoadScript
    pending: deque[BridgeSample]
    produced: int = 0
    dropped: int = 0


class SimBackend:
    """The simulated plant behind the `DaqBackend` interface (see the module docstring).

    Built by the daemon as `SimBackend(**options)` from `[daq.options]`, validated by
    `SimBackend.Options`.
    """

    Options = SimOptions
    hardware: bool

    def __init__(
        self,
        plants: Mapping[str, PlantConfig | Mapping[str, Any]] | None = None,
        *,
        seed: int = 0,
        realtime: bool = False,
        default: PlantConfig | Mapping[str, Any] | None = None,
        sensors: Mapping[str, SensorPlantConfig | Mapping[str, Any]] | None = None,
        max_bridge_samples: int = 4096,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.hardware = bool(realtime)
        self.seed = int(seed)
        self._configs: dict[str, PlantConfig] = {
            name: c if isinstance(c, PlantConfig) else PlantConfig.from_mapping(name, c)
            for name, c in (plants or {}).items()
        }
        if default is None:
            self._default = PlantConfig()
        elif isinstance(default, PlantConfig):
            self._default = default
        else:
            self._default = PlantConfig.from_mapping("default", default)
        self._sensor_configs: dict[str, SensorPlantConfig] = {
            name: c if isinstance(c, SensorPlantConfig) else SensorPlantConfig.from_mapping(name, c)
            for name, c in (sensors or {}).items()
        }
        self.max_bridge_samples = int(max_bridge_samples)
        self._clock = clock
        self._t0 = 0.0
        self._t = 0.0
        self._actuators: dict[str, _Actuator] = {}
        self._sensors: dict[str, _Sensor] = {}
        self._state = "new"

    # ---- DaqBackend ---------------------------------------------------------------------

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Builds one plant per actuator and one simulated shaft per sensor channel."""
        if self._state != "new":
            raise DaqError(f"sim: open() called on a backend that is {self._state}")
        self._open_sensors(list(sensors))
        names = list(actuators)
        if len(set(names)) != len(names):
            raise DaqError(f"sim: duplicate actuator names in {names}")
        stray = sorted(set(self._configs) - set(names))
        if stray:
            raise DaqError(f"sim: plant settings for actuators that are not opened: {stray}")
        for name in names:
            cfg = self.plant_config(name)
            try:
                plant = Plant(
                    params=dict(cfg.params) if cfg.params else None,
                    seed=cfg.seed if cfg.seed is not None else self.actuator_seed(name),
                    preset=cfg.preset,
                )
                _schedule(name, plant, cfg.cooling, cfg.load)
                sag = cfg.supply_sag if cfg.drive()[0] == "pwm" else 0.0
                act = _Actuator(plant=plant, drive=cfg.drive(), supply_sag=sag)
                act.last = plant.step(0.0, 0.0, *act.drive)
            except SmactlError as e:
                raise DaqError(f"sim: actuator '{name}': {e}") from e
            self._actuators[name] = act
        self._t0 = self._clock()
        self._t = 0.0
        self._state = "open"

    def read(self) -> Sample:
        """The latest sample of every plant (in real time, after catching up with the clock)."""
        self._check_open()
        if self.hardware:
            self._catch_up()
        sensors: dict[str, list[BridgeSample]] = {}
        for name, sen in self._sensors.items():
            sensors[name] = list(sen.pending)
            sen.pending.clear()
        return Sample(
            t=self._t,
            actuators={
                name: _to_sample(a.last, a.reported_supply()) for name, a in self._actuators.items()
            },
            sensors=sensors,
        )

    def command(self, currents: Mapping[str, float]) -> None:
        """Sets the commands applied from now on (held until the next command), each in its
        plant's driver unit (A for a current source, V, a PWM duty or W)."""
        self._check_open()
        unknown = sorted(set(currents) - set(self._actuators))
        if unknown:
            raise DaqError(f"sim: command for unknown actuator(s) {unknown}")
        if self.hardware:
            self._catch_up()
        for name, current in currents.items():
            self._actuators[name].command_a = float(current)

    def advance(self, dt: float) -> None:
        """Simulated clock: steps every plant by `dt` s. Real time: does nothing."""
        self._check_open()
        if self.hardware:
            return
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"sim: advance(dt) needs a finite dt >= 0, got {dt}")
        self._step_all(dt)

    def close(self) -> None:
        """Zeroes every command; safe to call twice."""
        for a in self._actuators.values():
            a.command_a = 0.0
        self._state = "closed"

    # ---- extras ---------------------------------------------------------------------------

    def schedule_disturbances(
        self,
        actuator: str,
        cooling: Sequence[tuple[float, ...]],
        load: Sequence[tuple[float, float]],
    ) -> None:
        """The optional disturbance hook (docs/plugins.md, "Disturbances"): from each cooling
        event's `t` on (backend seconds since `open()`), the convection is `factor` times the
        undisturbed one, with a relative random fluctuation of `fluctuation_rms`; each load
        event changes the bias spring's force by `delta_n` (cumulative). Scheduled on the
        actuator's plant, on top of its configured events."""
        self._check_open()
        try:
            _schedule(actuator, self.plant(actuator), cooling, load)
        except SmactlError as e:
            raise DaqError(f"sim: actuator '{actuator}': {e}") from e

    @property
    def t(self) -> float:
        """Backend time since `open()`, s."""
        return self._t

    def actuator_seed(self, name: str) -> int:
        """The seed an actuator gets when its settings name none: the backend's seed and the
        name's CRC-32, mixed (deterministic across runs and machines)."""
        return (self.seed * _SEED_MIX + zlib.crc32(name.encode())) & _U64

    def plant_config(self, name: str) -> PlantConfig:
        """How actuator `name`'s plant is (or will be) built: its settings, else the default."""
        return self._configs.get(name, self._default)

    def plant(self, name: str) -> Plant:
        """The plant behind actuator `name` (to schedule disturbances while running, say)."""
        try:
            return self._actuators[name].plant
        except KeyError:
            raise DaqError(f"sim: no actuator '{name}'") from None

    def last_sample(self, name: str) -> dict[str, Any]:
        """The full last plant sample of actuator `name` (truth and measurements)."""
        try:
            return dict(self._actuators[name].last)
        except KeyError:
            raise DaqError(f"sim: no actuator '{name}'") from None

    def shaft(self, name: str) -> ShaftSimulator:
        """The simulated shaft behind sensor channel `name`."""
        try:
            return self._sensors[name].shaft
        except KeyError:
            raise DaqError(f"sim: no sensor '{name}'") from None

    def sensor_seed(self, name: str) -> int:
        """The seed a sensor's shaft gets when its settings name none (as `actuator_seed`, with
        the prefix `sensor:` so that an actuator and a sensor of one name differ)."""
        return self.actuator_seed("sensor:" + name)

    def diagnostics(self) -> dict[str, Any]:
        """Per sensor channel: bridge samples produced and dropped (buffer full between reads)."""
        return {
            "sensors": {
                n: {"produced": s.produced, "dropped": s.dropped} for n, s in self._sensors.items()
            }
        }

    @property
    def input_faults(self) -> dict[str, int]:
        """Per actuator, how many plant steps had an unusable command (e.g. nan, taken as 0 A)."""
        return {name: a.input_faults for name, a in self._actuators.items()}

    def snapshot(self) -> dict[str, Any]:
        """Every plant's state, commands and the backend time (restorable bit for bit); the
        simulated shafts are not part of it."""
        return {
            "t": self._t,
            "plants": {name: a.plant.snapshot() for name, a in self._actuators.items()},
            "commands": {name: a.command_a for name, a in self._actuators.items()},
            "last": {name: dict(a.last) for name, a in self._actuators.items()},
        }

    def restore(self, snap: Mapping[str, Any]) -> None:
        """Restores a `snapshot()` of a backend opened with the same actuators."""
        self._check_open()
        if set(snap["plants"]) != set(self._actuators):
            raise DaqError(
                f"sim: snapshot actuators {sorted(snap['plants'])} are not the open "
                f"{sorted(self._actuators)}"
            )
        for name, text in snap["plants"].items():
            a = self._actuators[name]
            try:
                a.plant.restore(text)
            except SmactlError as e:
                raise DaqError(f"sim: actuator '{name}': {e}") from e
            a.command_a = float(snap["commands"][name])
            a.last = dict(snap["last"][name])
        self._t = float(snap["t"])
        self._t0 = self._clock() - self._t

    # ---- internals ------------------------------------------------------------------------

    def _open_sensors(self, names: list[str]) -> None:
        if len(set(names)) != len(names):
            raise DaqError(f"sim: duplicate sensor names in {names}")
        stray = sorted(set(self._sensor_configs) - set(names))
        if stray:
            raise DaqError(f"sim: shaft settings for sensors that are not opened: {stray}")
        if not names:
            return
        from smactl.daq.shaft import ShaftParams, ShaftSimulator, with_changes

        for name in names:
            cfg = self._sensor_configs.get(name, SensorPlantConfig())
            if isinstance(cfg.load, str) and cfg.load not in SENSOR_LOADS:
                raise DaqError(
                    f"sim: sensor '{name}': load must be one of {list(SENSOR_LOADS)} or "
                    f"[fx_n, fy_n], got {cfg.load!r}"
                )
            if isinstance(cfg.load, tuple) and len(cfg.load) != 2:
                raise DaqError(f"sim: sensor '{name}': a constant load is [fx_n, fy_n]")
            try:
                changes = {
                    k: tuple(v) if isinstance(v, list | tuple) else v
                    for k, v in (cfg.params or {}).items()
                }
                params = with_changes(ShaftParams(), **changes)
            except (TypeError, ValueError) as e:
                raise DaqError(f"sim: sensor '{name}': params: {e}") from e
            seed = cfg.seed if cfg.seed is not None else self.sensor_seed(name)
            sim = ShaftSimulator(params, seed=seed, t_on_s=cfg.t_on_s)
            self._sensors[name] = _Sensor(
                sim,
                _LoadScript(cfg, params.sample_hz, seed),
                deque(maxlen=self.max_bridge_samples),
            )

    def _step_sensors(self, t: float) -> None:
        """Produces every shaft sample due by backend time `t` (sample k at k / sample_hz)."""
        from smactl.daq.shaft import bridge_samples

        for sen in self._sensors.values():
            due = math.floor(t * sen.shaft.p.sample_hz + 1e-9)
            n = due - sen.produced
            if n <= 0:
                continue
            out = sen.shaft.advance(sen.script.take(n))
            sen.produced = due
            over = len(sen.pending) + n - self.max_bridge_samples
            if over > 0:
                sen.dropped += over
            sen.pending.extend(bridge_samples(out))

    def _check_open(self) -> None:
        if self._state != "open":
            raise DaqError(f"sim: backend is {self._state}, not open")

    def _catch_up(self) -> None:
        now = self._clock() - self._t0
        if now > self._t:
            self._step_all(now - self._t)

    def _step_all(self, dt: float) -> None:
        # Long gaps (a paused process) are integrated in 1 s pieces, well below the plant's
        # per-call limit.
        remaining = dt
        t = self._t
        while True:
            piece = min(remaining, 1.0)
            for a in self._actuators.values():
                s = a.plant.step(a.command_a, piece, a.drive[0], a.supply())
                if s["input_fault"]:
                    a.input_faults += 1
                a.last = s
            remaining -= piece
            t = self._t + dt - max(remaining, 0.0)
            if self._sensors:
                self._step_sensors(t)
            if remaining <= 0.0:
                break
        self._t += dt


def _schedule(
    name: str,
    plant: Plant,
    cooling: Sequence[tuple[float, ...]],
    load: Sequence[tuple[float, float]],
) -> None:
    """Schedules cooling events `(t, factor[, fluctuation_rms])` and load events
    `(t, delta_n)` on `plant` (actuator `name`'s)."""
    for event in cooling:
        if len(event) not in (2, 3):
            raise DaqError(
                f"sim: actuator '{name}': a cooling event is (t, factor) or "
                f"(t, factor, fluctuation_rms), got {event}"
            )
        plant.schedule_cooling(*event)
    for t, delta_n in load:
        plant.schedule_load(t, delta_n)


#: A plant step's keys that are `ActuatorSample`'s fields (the same names).
_SAMPLE_KEYS = tuple(f.name for f in fields(ActuatorSample))


def _to_sample(s: Mapping[str, Any], supply_v: float = math.nan) -> ActuatorSample:
    # What the plant does not measure (a wire temperature) keeps the sample's default, nan.
    return ActuatorSample(**{k: s[k] for k in _SAMPLE_KEYS if k in s}, supply_v=supply_v)
