"""`fault`: a backend around any other that breaks it on a schedule, the way real DAQs break.

```toml
[daq]
backend = "fault"
[daq.options]
inner = "sim"                      # any backend name or module:Class
[daq.options.inner_options]        # the inner backend's own [daq.options]
[[daq.options.faults]]
kind = "frozen"
actuator = "wire1"                 # optional: default every actuator
start_s = 5.0                      # time since open (see below)
duration_s = 2.0                   # optional: default until the end
while_exists = "/tmp/smactl-fault" # optional: and only while this file exists
```

Each fault changes what the wrapped backend returns or does (never a flag the loop reads): the
loop must find it from the readings, exceptions and timing alone. The kinds (`KINDS`):

- `stale`: the sample from before the fault again, its time not moving (with `actuator`: that
  reading only);
- `frozen`: the measured values bit-identical to those before the fault, their time moving;
- `nan`: every measured value of the reading nan;
- `spike`: the strain off by `value` (0.5) every `every_n`-th read (10), the first read included;
- `offset`: the strain off by `value` (0.06): a knocked or re-zeroed sensor;
- `slow_read`: `read()` takes `delay_s` (0.2; see the time below);
- `read_error`: `read()` raises `DaqError`;
- `command_error`: `command()` raises `DaqError`; a command of every current at zero goes
  through unless `fail_zero` (the driver's disable still works);
- `clock_jump` / `clock_back`: the backend's time (the sample's and every reading's) `jump_s`
  (1.0) ahead / back;
- `disconnect`: every actuator: `read()` and `command()` raise `DaqError` and nothing reaches the
  inner backend; one actuator: its reading is missing and no current reaches it; afterwards it
  reconnects;
- `open_heater`: commands are taken but no current reaches the wire (zero to the inner backend);
  the reading shows current 0 and, while driven, voltage `value` (a current source at its
  compliance limit; default nan: not measured), 0 V otherwise;
- `loose_sensor`: the strain stuck at its value before the fault, plus noise of `noise` RMS
  (2e-4, seeded by `seed`);
- `resistance`: the measured voltage times `value` (10), so V/I leaves its band;
- `over_temperature`: the measured wire temperature (`temperature_measured_c`) reads `value`
  (200 C).

`read_error`, `slow_read`, `clock_jump` and `clock_back` act on the whole DAQ (`actuator` is
refused for them). Several faults may be active at once; they apply in the order given.

Time: `start_s` and `duration_s` count from `open()`: on a hardware inner backend on the
monotonic clock, on a simulated one in simulated time (the sum of `advance`). `clock()` is the
wrapper's monotonic clock: `time.monotonic()` on hardware; on a simulated backend its simulated
time plus every delay a `slow_read` injected, which a loop run on simulated time uses as its
clock (`ControlLoop(clock=backend.clock)`). A `slow_read` really sleeps on a hardware backend, or
with `sleep = true` (e.g. for the daemon, which paces a simulated backend on the wall clock);
otherwise it moves `clock()` only, and a loop paced on another clock does not see it.

Faults can also be started and ended from code (`begin`, `end`): tests and soak scripts.
"""

from __future__ import annotations

import math
import os
import random
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from smactl.daq.base import ActuatorSample, DaqBackend, DaqError, Sample
from smactl.daq.plugins import PluginError, create_backend, resolve_backend, validate_options

Kind = Literal[
    "stale",
    "frozen",
    "nan",
    "spike",
    "offset",
    "slow_read",
    "read_error",
    "command_error",
    "clock_jump",
    "clock_back",
    "disconnect",
    "open_heater",
    "loose_sensor",
    "resistance",
    "over_temperature",
]

#: Per kind, the magnitude keys it takes besides `kind`, `actuator`, `start_s`, `duration_s`.
KINDS: dict[str, tuple[str, ...]] = {
    "stale": (),
    "frozen": (),
    "nan": (),
    "spike": ("value", "every_n"),
    "offset": ("value",),
    "slow_read": ("delay_s", "sleep"),
    "read_error": (),
    "command_error": ("fail_zero",),
    "clock_jump": ("jump_s",),
    "clock_back": ("jump_s",),
    "disconnect": (),
    "open_heater": ("value",),
    "loose_sensor": ("noise", "seed"),
    "resistance": ("value",),
    "over_temperature": ("value",),
}
#: The kinds that act on the whole DAQ (no `actuator`).
WHOLE_DAQ = frozenset({"read_error", "slow_read", "clock_jump", "clock_back"})
#: `value` when a fault does not give one.
DEFAULT_VALUE: dict[str, float] = {
    "spike": 0.5,
    "offset": 0.06,
    "open_heater": math.nan,
    "resistance": 10.0,
    "over_temperature": 200.0,
}
_SCHEDULE = ("kind", "actuator", "start_s", "duration_s", "while_exists")


class FaultSpec(BaseModel):
    """One `[[daq.options.faults]]` entry: what breaks, where, when, and by how much."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    kind: Kind = Field(description="What breaks (see the module's table)")
    actuator: str | None = Field(None, description="The actuator it breaks; default: every one")
    start_s: float = Field(0.0, ge=0.0, description="Start, s since open()")
    duration_s: float | None = Field(None, gt=0.0, description="Length, s; default: to the end")
    value: float | None = Field(None, description="The kind's magnitude (see the table)")
    every_n: int = Field(10, ge=1, le=1_000_000, description="spike: every n-th read")
    delay_s: float = Field(0.2, gt=0.0, le=10.0, description="slow_read: how long a read takes")
    sleep: bool | None = Field(
        None, description="slow_read: really sleep (default: on a hardware backend only)"
    )
    fail_zero: bool = Field(False, description="command_error: a zero command fails too")
    jump_s: float = Field(1.0, gt=0.0, le=1e6, description="clock_jump/clock_back: how far, s")
    noise: float = Field(2e-4, ge=0.0, le=0.1, description="loose_sensor: strain noise RMS")
    seed: int = Field(0, ge=0, description="loose_sensor: noise seed")
    while_exists: str | None = Field(
        None,
        description="Active only while this file exists, within its window (`touch` it on a "
        "bench to inject the fault, remove it to end it)",
    )

    @model_validator(mode="after")
    def _keys_of_the_kind(self) -> FaultSpec:
        allowed = set(_SCHEDULE) | set(KINDS[self.kind])
        extra = sorted(self.model_fields_set - allowed)
        if extra:
            takes = ", ".join(KINDS[self.kind]) or "no magnitude"
            raise ValueError(f"{', '.join(extra)}: not a key of kind {self.kind!r} ({takes})")
        if self.actuator is not None and self.kind in WHOLE_DAQ:
            raise ValueError(f"kind {self.kind!r} acts on the whole DAQ: no actuator")
        return self

    def magnitude(self) -> float:
        """`value`, or the kind's default."""
        return self.value if self.value is not None else DEFAULT_VALUE.get(self.kind, math.nan)


class InnerOptions(BaseModel):
    """The wrapped backend of a backend around another (`fault`, `camera`): its name and its
    own options, both checked as the config's `[daq]` would be."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    inner: str = Field("sim", description="The wrapped backend: a built-in name or module:Class")
    inner_options: dict[str, Any] = Field(
        default_factory=dict, description="The wrapped backend's own options"
    )

    @field_validator("inner")
    @classmethod
    def _inner(cls, value: str) -> str:
        try:
            resolve_backend(value)
        except PluginError as err:
            raise ValueError(str(err)) from err
        return value

    @field_validator("inner_options")
    @classmethod
    def _inner_options(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        inner = info.data.get("inner")
        if inner is None:  # refused above
            return value
        problems = validate_options(resolve_backend(inner), value)
        if problems:
            own = "; ".join(str(p).removeprefix("daq.options.") for p in problems)
            raise ValueError(f"invalid options of backend {inner!r}: {own}")
        return value


class FaultOptions(InnerOptions):
    """`[daq.options]` of the `fault` backend."""

    faults: list[FaultSpec] = Field(default_factory=list, description="The faults, in order")


def innermost(backend: str, options: Mapping[str, Any]) -> tuple[str, Mapping[str, Any], str]:
    """The backend inside a chain of fault backends (`backend` itself if it is not one), its
    options and their key in the config (`daq.options.inner_options`)."""
    key = "daq.options"
    while backend == "fault":
        inner, options = options.get("inner", "sim"), options.get("inner_options") or {}
        backend, key = str(inner), key + ".inner_options"
    return backend, options, key


@dataclass
class _Fault:
    """A fault being run: its spec, its window and what it keeps between reads."""

    spec: FaultSpec
    until: float
    #: The sample or readings the fault holds on to, from when it became active.
    held: Sample | None = None
    reads: int = 0
    rng: random.Random = field(default_factory=random.Random)

    @classmethod
    def of(cls, spec: FaultSpec) -> _Fault:
        end = spec.start_s + spec.duration_s if spec.duration_s is not None else math.inf
        return cls(spec, end, rng=random.Random(spec.seed))

    def active(self, t: float) -> bool:
        """Whether the fault acts at schedule time `t` (within a nanosecond of a boundary
        counts as past it: a sum of periods falls just short in floating point); when it does
        not, it forgets what it held (a fault that begins again holds on to the readings of
        then)."""
        t += 1e-9
        on = self.spec.start_s <= t < self.until
        if on and self.spec.while_exists is not None:
            on = os.path.exists(self.spec.while_exists)
        if not on:
            self.held, self.reads = None, 0
        return on

    def hits(self, name: str) -> bool:
        return self.spec.actuator is None or self.spec.actuator == name


#: The measured values of a reading (what a frozen or dead channel changes).
MEASURED = ("strain", "current_a", "voltage_v", "temperature_measured_c")


def _measured(
    a: ActuatorSample, f: Callable[[float], float], fields: Sequence[str] = MEASURED
) -> ActuatorSample:
    """`a` with `f` applied to each of its measured `fields`."""
    return replace(a, **{k: f(getattr(a, k)) for k in fields})


class FaultBackend:
    """A `DaqBackend` around another, breaking it as `faults` say (see the module doc)."""

    Options = FaultOptions

    def __init__(
        self,
        inner: str = "sim",
        inner_options: Mapping[str, Any] | None = None,
        faults: Sequence[FaultSpec | Mapping[str, Any]] = (),
    ) -> None:
        opts = FaultOptions.model_validate(
            {"inner": inner, "inner_options": dict(inner_options or {}), "faults": list(faults)}
        )
        self.inner: DaqBackend = create_backend(opts.inner, opts.inner_options)
        #: The inner backend's: a fault changes what it returns, not how it is paced.
        self.hardware: bool = self.inner.hardware
        self.faults = [_Fault.of(s) for s in opts.faults]
        self._opened = math.nan
        self._sim_t = 0.0
        self._delays = 0.0
        self._last: Sample | None = None
        self._driven: dict[str, float] = {}
        #: The kinds active at the last read (for a test to know when one began).
        self.last_active: tuple[str, ...] = ()
        #: The fault kinds active at the last `command()` (a fault can begin between a
        #: period's read and its command).
        self.last_command_active: tuple[str, ...] = ()

    # -- time ---------------------------------------------------------------------------------

    def elapsed(self) -> float:
        """Time since `open()` that the schedule runs on (see the module doc)."""
        if self.hardware:
            return time.monotonic() - self._opened if math.isfinite(self._opened) else 0.0
        return self._sim_t

    def clock(self) -> float:
        """The wrapper's monotonic clock: the wall clock's on hardware, else simulated time
        plus the injected read delays (what a loop on simulated time uses as its clock)."""
        if self.hardware:
            return time.monotonic()
        return 100.0 + self._sim_t + self._delays

    # -- faults from code ---------------------------------------------------------------------

    def begin(self, kind: str, **spec: Any) -> FaultSpec:
        """Starts a fault of `kind` now, until `end` (or its `duration_s`); returns its spec."""
        s = FaultSpec.model_validate({"kind": kind, **spec, "start_s": self.elapsed()})
        self.faults.append(_Fault.of(s))
        return s

    def end(self, kind: str | None = None) -> None:
        """Ends every active fault of `kind` (of any kind: None) now."""
        t = self.elapsed()
        for f in self.faults:
            if (kind is None or f.spec.kind == kind) and f.active(t):
                f.until = t
        self.faults = [f for f in self.faults if f.until > t]  # what is over stays over

    def _active(self) -> list[_Fault]:
        t = self.elapsed()
        return [f for f in self.faults if f.active(t)]

    # -- the backend --------------------------------------------------------------------------

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Opens the inner backend; the schedule's time starts here. A fault naming an
        actuator that is not opened is a `DaqError`."""
        named = {f.spec.actuator for f in self.faults} - {None}
        unknown = sorted(n for n in named if n is not None and n not in actuators)
        if unknown:
            raise DaqError(
                f"fault backend: no actuator {', '.join(unknown)} (opened: {', '.join(actuators)})"
            )
        self.inner.open(actuators, sensors)
        self._opened = time.monotonic()

    def read(self) -> Sample:
        """The inner backend's sample, as the active faults change it."""
        active = self._active()
        self.last_active = tuple(f.spec.kind for f in active)
        for f in active:
            if f.spec.kind == "slow_read":
                self._delay(f.spec)
        for f in active:
            if f.spec.kind == "read_error":
                raise DaqError("injected read error")
            if f.spec.kind == "disconnect" and f.spec.actuator is None:
                raise DaqError("DAQ disconnected (injected)")
        sample = self.inner.read()
        for f in active:
            sample = self._apply(f, sample)
        self._last = sample
        return sample

    def command(self, currents: Mapping[str, float]) -> None:
        """The currents to the inner backend, as the active faults let them through."""
        active = self._active()
        self.last_command_active = tuple(f.spec.kind for f in active)
        out = dict(currents)
        for f in active:
            kind, name = f.spec.kind, f.spec.actuator
            if kind == "disconnect" and name is None:
                raise DaqError("DAQ disconnected (injected)")
            if kind == "command_error":
                hit = [v for n, v in out.items() if f.hits(n)]
                if f.spec.fail_zero or any(v != 0.0 for v in hit):
                    raise DaqError("injected command error")
            if kind in ("disconnect", "open_heater"):
                out = {n: 0.0 if f.hits(n) else v for n, v in out.items()}
        self._driven.update(currents)
        self.inner.command(out)

    def advance(self, dt: float) -> None:
        """Moves the inner backend (and a simulated schedule) on by `dt`."""
        self.inner.advance(dt)
        if not self.hardware:
            self._sim_t += dt

    def close(self) -> None:
        """Closes the inner backend."""
        self.inner.close()

    def diagnostics(self) -> dict[str, Any]:
        """The inner backend's diagnostics (if it has them) and the faults active now."""
        inner = getattr(self.inner, "diagnostics", None)
        out = dict(inner()) if callable(inner) else {}
        out["faults_active"] = [f.spec.kind for f in self._active()]
        return out

    # -- what each kind does to a sample ------------------------------------------------------

    def _delay(self, spec: FaultSpec) -> None:
        if spec.sleep if spec.sleep is not None else self.hardware:
            time.sleep(spec.delay_s)
        else:
            self._delays += spec.delay_s

    def _apply(self, f: _Fault, sample: Sample) -> Sample:
        """`sample` as fault `f` changes it."""
        kind = f.spec.kind
        if f.held is None:  # what the fault holds on to: the last sample before it began
            f.held = self._last if self._last is not None else sample
        f.reads += 1
        if kind == "stale" and f.spec.actuator is None:
            return f.held
        if kind in ("clock_jump", "clock_back"):
            dt = f.spec.jump_s if kind == "clock_jump" else -f.spec.jump_s
            acts = {n: replace(a, t=a.t + dt) for n, a in sample.actuators.items()}
            return Sample(sample.t + dt, acts, sample.sensors)
        actuators: dict[str, ActuatorSample] = {}
        for name, a in sample.actuators.items():
            if not f.hits(name):
                actuators[name] = a
            elif kind != "disconnect":
                actuators[name] = self._reading(f, name, a)
        return Sample(sample.t, actuators, sample.sensors)

    def _reading(self, f: _Fault, name: str, a: ActuatorSample) -> ActuatorSample:
        """Actuator `name`'s reading `a` as fault `f` changes it."""
        kind, v = f.spec.kind, f.spec.magnitude()
        before = f.held.actuators.get(name, a) if f.held is not None else a
        if kind == "stale":
            return before
        if kind == "frozen":
            return replace(a, **{k: getattr(before, k) for k in MEASURED})
        if kind == "nan":
            return _measured(a, lambda _: math.nan)
        if kind == "spike":
            return replace(a, strain=a.strain + v) if (f.reads - 1) % f.spec.every_n == 0 else a
        if kind == "offset":
            return replace(a, strain=a.strain + v)
        if kind == "open_heater":
            volts = v if self._driven.get(name, 0.0) > 0.0 else 0.0
            return replace(a, current_a=0.0, voltage_v=volts)
        if kind == "loose_sensor":
            return replace(a, strain=before.strain + f.rng.gauss(0.0, f.spec.noise))
        if kind == "resistance":
            return replace(a, voltage_v=a.voltage_v * v)
        if kind == "over_temperature":
            return replace(a, temperature_measured_c=v)
        return a  # command-side kinds leave the reading alone
