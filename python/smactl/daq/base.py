"""The DAQ interface every backend implements: read a sample, command currents.

Backends are either *hardware* (their samples arrive on the wall clock: the caller paces the loop
with a monotonic clock) or *simulated* (their time only moves when the caller calls `advance`, so
identification, `smactl sim` and `smactl demo` run as fast as the CPU allows). A third-party
backend is any class implementing `DaqBackend`, named `module:Class` in the config.

Conventions: SI units, strain as a fraction, times in seconds since `open()`. A missing or
invalid reading is `nan`, never an exception; an exception (`DaqError`) means the DAQ itself
failed. The daemon judges staleness from each reading's `t` against its own clock.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

#: A measured current at or below this (A) is not divided by: at zero current V/I is the
#: measurement's noise over its noise (the simulated wire's 0.5 mA RMS gave -0.4 ohm), and
#: every wire smactl drives carries more (the thesis's lowest current is 150 mA).
MIN_DIVISOR_CURRENT_A = 0.01


class DaqError(RuntimeError):
    """The DAQ failed as a whole (bus down, device gone); every actuator goes to a safe state."""


@dataclass(frozen=True, slots=True)
class ActuatorSample:
    """One actuator's latest measurements.

    `t` is when this reading was taken (backend time, s); `temperature_measured_c` is a
    measured wire temperature (a thermocouple, an IR sensor: nan where there is none; the loop
    cuts the current above its limit); `strain_true` and `temperature_true_c` are only known to
    simulated plants (nan elsewhere).
    """

    t: float
    strain: float
    current_a: float = math.nan
    voltage_v: float = math.nan
    strain_true: float = math.nan
    temperature_true_c: float = math.nan
    temperature_measured_c: float = math.nan
    #: A PWM driver's measured supply voltage (V; nan where it is not measured): the loop then
    #: sends each duty corrected to it, so the wire gets the power the model planned.
    supply_v: float = math.nan
    #: How old the strain is when this reading is read (s): a camera frame's capture time to
    #: the read (nan where not known, every other sensor). The loop logs it and the controller
    #: advances the strain over it (`latency_compensation`).
    latency_s: float = math.nan

    @property
    def resistance_ohm(self) -> float:
        """V/I when both are measured and the current is large enough to divide by (above
        `MIN_DIVISOR_CURRENT_A`), else nan."""
        v, i = self.voltage_v, self.current_a
        if math.isfinite(v) and math.isfinite(i) and i > MIN_DIVISOR_CURRENT_A:
            return v / i
        return math.nan


@dataclass(frozen=True, slots=True)
class BridgeSample:
    """One sample of a sensor channel's bridge voltages (V, after the amplifier), e.g. the four
    half bridges of a sensorized shaft, and the reference force when a reference F/T sensor is
    present (nan otherwise)."""

    t: float
    volts: tuple[float, ...]
    reference_n: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera frame measured (the `camera` backend, `smactl.daq.camera`): its capture
    time (backend time, s), its number and the frames dropped before it, whether the marker was
    found (else `reason`), the dots' undistorted centroids in the region's pixels `(x0, y0, x1,
    y1)` (NaN where not found), the tracked dot's displacement (mm) and the strain, the time
    it took to measure (ready minus capture, s), and on the frames chosen for the log the
    frame itself, compressed (`image`, in `image_format`: `jpeg` or `png`)."""

    t_capture: float
    index: int
    ok: bool
    reason: str
    displacement_mm: float
    strain: float
    dots_px: tuple[float, float, float, float]
    dropped: int = 0
    processing_s: float = math.nan
    image: bytes | None = None
    image_format: str = ""


@dataclass(frozen=True, slots=True)
class Sample:
    """Everything a backend measured since the previous `read()`.

    `actuators` holds the latest reading per actuator; `sensors` every bridge sample per sensor
    channel since the previous read (sensors run faster than the control loop); `cameras`
    every camera frame measured since the previous read, per actuator (the `camera` backend).
    """

    t: float
    actuators: Mapping[str, ActuatorSample]
    sensors: Mapping[str, Sequence[BridgeSample]] = field(default_factory=dict)
    cameras: Mapping[str, Sequence[CameraFrame]] = field(default_factory=dict)


@runtime_checkable
class DaqBackend(Protocol):
    """What smactl needs of a DAQ. Implement it to bring your own hardware.

    Lifecycle: `open(actuators, sensors)` once, then per control period `read()`, `command()`
    and, on simulated backends, `advance(dt)`; `close()` at the end (also after errors). On close
    a hardware backend must leave every output at zero current.
    """

    #: True: samples arrive on the wall clock. False: time advances only through `advance`.
    hardware: bool

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Connect and prepare the named actuators and sensor channels."""
        ...

    def read(self) -> Sample:
        """The latest measurements; raise `DaqError` only if the DAQ as a whole failed."""
        ...

    def command(self, currents: Mapping[str, float]) -> None:
        """Set each named actuator's command, in its input's unit (A for a current input, V,
        a PWM duty or W for the others); already clamped by the caller."""
        ...

    def advance(self, dt: float) -> None:
        """Simulated backends: move time forward by `dt` seconds. Hardware: do nothing."""
        ...

    def close(self) -> None:
        """Zero every output and release the DAQ; safe to call twice."""
        ...


def describe(backend: Any) -> str:
    """A short human name for a backend instance, for logs and errors."""
    cls = type(backend)
    return f"{cls.__module__}:{cls.__qualname__}"
