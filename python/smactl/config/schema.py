"""The daemon's TOML config as pydantic models: every key, its type, default and limits.

One file, four sections: `[daemon]` (loop period, control socket, logs, watchdog), `[daq]` (the
backend and its options), `[[actuator]]` (one table per SMA wire) and `[[sensor]]` (Nitinol force
sensor channels). Every key is documented in the `Field(description=...)` of its model below and
in the shipped example `smactl/data/smactl.example.toml`.

Validation is strict: unknown keys are errors, numbers must be numbers (a quoted "0.5" is
refused, so is `true` where a number is expected), and every error names the key as a dotted path
(`actuator[1].u_max_a`), the value found and the reason. All problems of a file are collected and
raised together as one `ConfigError` (`smactl.config.load`).

Relative file paths in the file (`model`, `calibration`, `log_dir`, `socket`) are relative to the
directory of the config file, so a config and its model files can move together.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationInfo,
    field_validator,
    model_validator,
)

from smactl.config.modes import Mode
from smactl.config.paths import default_log_dir, default_socket_path, default_state_dir
from smactl.config.problems import Problem

#: Absolute ceiling of any configured current (A): the CAN protocol's `Current` signal range
#: (16 bits of 0.1 mA), about 1.6x Dynalloy's 1 s contraction current of its thickest (0.020")
#: Flexinol; a typo such as `u_max_a = 50` must not reach the driver. A wire's own ceiling is its
#: `u_max_a` (the default 0.5 A is the thesis wire's).
HARD_MAX_CURRENT_A = 6.5
#: Absolute ceiling of a voltage input's limits and of any supply voltage (V).
HARD_MAX_VOLTAGE_V = 100.0
#: Absolute ceiling of a power input's limits (W).
HARD_MAX_POWER_W = 200.0
#: The input kinds (`[[actuator]] input`), the unit of their limits and their absolute ceiling.
INPUT_UNITS: dict[str, tuple[str, float]] = {
    "current": ("A", HARD_MAX_CURRENT_A),
    "voltage": ("V", HARD_MAX_VOLTAGE_V),
    "pwm": ("duty", 1.0),
    "power": ("W", HARD_MAX_POWER_W),
}
#: Absolute bound of any strain setpoint (fraction): beyond any SMA's recoverable strain.
STRAIN_LIMIT = 0.1
#: Absolute ceiling of the temperature limit (C): below where NiTi's shape setting (about 400-500
#: C) begins to change the wire; the default `temp_max_c` is 120 C.
HARD_MAX_TEMPERATURE_C = 400.0
#: Longest stale timeout (s): 10 of the slowest periods (1 s), 333 of the default 30 ms. The
#: stale check is what stops a wire being heated on an old reading; a longer timeout would let
#: that go on for longer than any reading may lag (and 1e308 was accepted: no check at all).
MAX_STALE_TIMEOUT_S = 10.0
#: Longest `switched_on_s` (s, about 30 years): the drift model is at its warm state long
#: before, and the bound keeps the clock arithmetic finite.
MAX_SWITCHED_ON_S = 1e9
#: Longest experiment name (characters): it goes into every log's metadata and `status`.
MAX_EXPERIMENT_CHARS = 256
#: Names of actuators and sensors: they become MCAP topic segments (`/sma/NAME/state`).
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
#: Backend names built into smactl; anything else must be `module:Class`.
BUILTIN_BACKENDS = ("sim", "can", "replay", "fault", "camera")
_PLUGIN_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][\w.]*$")

#: What an actuator's driver is commanded (`[[actuator]] input`).
InputKind = Literal["current", "voltage", "pwm", "power"]

Number = Annotated[float, Strict()]
Integer = Annotated[int, Strict()]
Boolean = Annotated[bool, Strict()]
String = Annotated[str, Strict()]


def _scalar(value: Any) -> Any:
    if isinstance(value, bool | int | float | str):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError("must be a finite number")
        return value
    raise ValueError("must be a number, a boolean or a string (tables and arrays are refused)")


#: A pass-through value for the Rust core's tables (`[actuator.mpc]` ...): validated there.
Scalar = Annotated[Any, BeforeValidator(_scalar)]


def _path_string(value: Any) -> Any:
    if isinstance(value, Path):
        return value
    if not isinstance(value, str) or not value:
        raise ValueError("must be a non-empty string (a file path)")
    return Path(value)


PathValue = Annotated[Path, BeforeValidator(_path_string)]


def _expand(path: Path) -> Path:
    """`path` with `~` or `~user` expanded; `ValueError` (a config problem) when there is no
    such user or no home directory, which `Path.expanduser` raises as a `RuntimeError`."""
    try:
        return path.expanduser()
    except RuntimeError as err:
        raise ValueError(
            f"cannot expand {path.parts[0]!r}: no such user or home directory"
        ) from err


def _resolve(path: Path, info: ValidationInfo) -> Path:
    """Make `path` absolute: relative to the config file's directory (context `base_dir`)."""
    path = _expand(path)
    if path.is_absolute():
        return path
    base = (info.context or {}).get("base_dir")
    return (Path(base) if base is not None else Path.cwd()) / path


def _env(info: ValidationInfo) -> Mapping[str, str]:
    env = (info.context or {}).get("env")
    return os.environ if env is None else env


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class DaemonConfig(_Section):
    """`[daemon]`: the loop, the control socket, the logs and the systemd watchdog."""

    period_s: Number = Field(
        0.03,
        gt=0.0,
        le=1.0,
        description="Control period in seconds (the thesis's Ts = 30 ms). Kept on a monotonic "
        "clock; every overrun is counted and logged on /loop.",
    )
    socket: PathValue | None = Field(
        None,
        description="Path of the control socket (Unix domain, mode 0660). Default: "
        "$RUNTIME_DIRECTORY/smactl.sock, else /run/smactl/smactl.sock if /run/smactl exists, "
        "else $XDG_RUNTIME_DIR/smactl/smactl.sock, else /tmp/smactl-UID/smactl.sock.",
    )
    socket_idle_s: Number = Field(
        30.0,
        ge=1.0,
        le=3600.0,
        description="Seconds a control-socket client may stay connected without sending a "
        "complete request (idle, or stuck in a partial line) before it is closed, so idle "
        "connections cannot lock the operators out (1 .. 3600).",
    )
    log_dir: PathValue | None = Field(
        None,
        description="Directory of the MCAP logs, one file per run. Default: $LOGS_DIRECTORY "
        "(systemd LogsDirectory=) or ./smactl-logs.",
    )
    log_flush_s: Number = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="Seconds between forced chunk flushes of the MCAP log: a run killed with "
        "SIGKILL loses at most about this much (at most 1 s).",
    )
    log_queue: Integer = Field(
        8192,
        ge=16,
        le=1_000_000,
        description="Capacity (messages) of the logger's queue; when full, messages are dropped "
        "and counted, never waited for.",
    )
    state_dir: PathValue | None = Field(
        None,
        description="Directory of what must outlive the process: the latched faults "
        "(latches.json), so a crash or a watchdog kill after a fault does not bring a wire "
        "back. Default: $STATE_DIRECTORY (systemd StateDirectory=), else the log directory.",
    )
    self_clearing_faults: list[String] = Field(
        default_factory=list,
        max_length=32,
        description="Fault codes that clear themselves once their cause is gone, instead of "
        "latching until `smactl clear`. Simulated backends only: a hardware backend refuses "
        "to start with any.",
    )
    on_log_error: Literal["safe", "continue"] | None = Field(
        None,
        description='What the loop does when the log stops (disk full, file removed): "safe" '
        "puts every actuator at zero current until a restart (the run is not recorded any "
        'more), "continue" keeps controlling, unhealthy. Reported either way (stderr, '
        "STATUS=, status). Default: safe on a hardware backend, continue on a simulated one.",
    )
    watchdog: Boolean = Field(
        True,
        description="Send WATCHDOG=1 to systemd while the loop is healthy (only when systemd "
        "asks for it: WatchdogSec= in the unit).",
    )
    realtime_priority: Integer | None = Field(
        None,
        ge=1,
        le=99,
        description="SCHED_FIFO priority of the loop's thread (1-99; unset: normal scheduling). "
        "Applied when permitted (LimitRTPRIO= in the unit, CAP_SYS_NICE or root); `smactl run` "
        "says whether it got it.",
    )
    lock_memory: Boolean = Field(
        False,
        description="mlockall: no page swapped out or faulted in mid-period (LimitMEMLOCK= in "
        "the unit, or CAP_IPC_LOCK); said whether got.",
    )
    cpu_affinity: list[Integer] | None = Field(
        None,
        min_length=1,
        description="CPUs the loop's thread runs on, e.g. [3] for a core isolated with "
        "isolcpus=; said whether got.",
    )
    live: Boolean = Field(
        False,
        description="Serve the run's topics live over the Foxglove WebSocket protocol "
        "(foxglove-sdk, the `live` extra): read-only (no publishing, parameters or services "
        "from clients), the same schemas as the log, the events also as foxglove.Log on /log.",
    )
    live_host: String = Field(
        "127.0.0.1",
        min_length=1,
        description="Where the live view listens: loopback by default. Another address serves "
        "it to the network WITHOUT authentication: anyone who reaches the port sees the run.",
    )
    live_port: Integer = Field(8765, ge=1, le=65535, description="The live view's TCP port.")
    experiment: String | None = Field(
        None,
        max_length=MAX_EXPERIMENT_CHARS,
        description="Optional experiment name, written into the log's `run` metadata "
        f"(at most {MAX_EXPERIMENT_CHARS} characters).",
    )

    @field_validator("socket", "log_dir", "state_dir")
    @classmethod
    def _absolute(cls, value: Path | None, info: ValidationInfo) -> Path | None:
        return None if value is None else _resolve(value, info)

    @model_validator(mode="after")
    def _defaults(self, info: ValidationInfo) -> DaemonConfig:
        if self.socket is None:
            self.socket = default_socket_path(_env(info))
        if self.log_dir is None:
            self.log_dir = default_log_dir(_env(info))
        if self.state_dir is None:
            self.state_dir = default_state_dir(self.log_dir, _env(info))
        return self


#: The option naming a file, per built-in backend.
_FILE_OPTIONS = {"replay": "log", "can": "dbc"}


class DaqConfig(_Section):
    """`[daq]`: which backend talks to the wires and sensors."""

    backend: String = Field(
        "sim",
        description='"sim" (the simulated plant), "can" (python-can + the shipped DBC), '
        '"replay" (an MCAP log as the source), "fault" (another backend broken on a schedule: '
        'docs/plugins.md), "camera" (strain from cameras around another backend: '
        'docs/camera.md) or "module:Class" (your own DaqBackend).',
    )
    options: dict[str, Any] = Field(
        default_factory=dict,
        description="`[daq.options]`: keyword arguments of the backend's constructor, validated "
        "by the backend (see docs/plugins.md; the can backend's keys are in smactl.daq.can).",
    )

    @field_validator("backend")
    @classmethod
    def _backend_name(cls, value: str) -> str:
        if value in BUILTIN_BACKENDS or _PLUGIN_RE.match(value):
            return value
        raise ValueError(
            f"must be one of {', '.join(BUILTIN_BACKENDS)} or 'module:Class' (e.g. 'mylab.daq:Rig')"
        )

    @field_validator("options")
    @classmethod
    def _relative_files(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        """The built-in backends' file options (`log` of replay, `dbc` of can, and theirs
        inside a fault backend's `inner_options`), when relative, are relative to the config
        file's folder, like every other path in the file."""
        return _relative_files(info.data.get("backend", ""), value, info)


def _relative_files(backend: Any, options: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
    """`options` of `backend` with its file option resolved (see `DaqConfig.options`)."""
    inner = options.get("inner", "sim")
    if backend == "camera" and isinstance(options.get("cameras"), dict):
        options = {**options, "cameras": _camera_files(options["cameras"], info)}
    if (
        backend in ("fault", "camera")
        and isinstance(inner, str)
        and isinstance(options.get("inner_options"), dict)
    ):
        return {**options, "inner_options": _relative_files(inner, options["inner_options"], info)}
    key = _FILE_OPTIONS.get(backend) if isinstance(backend, str) else None
    v = options.get(key) if key else None
    if key and isinstance(v, str) and v and not _expand(Path(v)).is_absolute():
        return {**options, key: str(_resolve(Path(v), info))}
    return options


def _camera_files(cameras: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
    """The camera backend's calibration files and file or folder sources, relative to the
    config file's folder (a device, `/dev/videoN` or N, and `synthetic` are not files)."""
    out: dict[str, Any] = {}
    for name, spec in cameras.items():
        if isinstance(spec, dict):
            spec = dict(spec)
            for key in ("calibration", "source"):
                v = spec.get(key)
                if not isinstance(v, str) or not v:
                    continue
                device = v.isdigit() or v.startswith("/dev/") or v == "synthetic"
                if not (key == "source" and device) and not _expand(Path(v)).is_absolute():
                    spec[key] = str(_resolve(Path(v), info))
        out[name] = spec
    return out


def _check_name(value: str) -> str:
    if not NAME_RE.match(value):
        raise ValueError("must be 1-64 characters of A-Z, a-z, 0-9, '_' or '-'")
    return value


#: An actuator's or sensor's name: it becomes a topic segment.
Name = Annotated[str, Strict(), AfterValidator(_check_name)]
#: Each limit that must lie above another key of the same table, and that key.
_ABOVE = {
    "u_max_a": "u_min_a",
    "u_max": "u_min",
    "strain_max": "strain_min",
    "resistance_max_ohm": "resistance_min_ohm",
}


class ActuatorConfig(_Section):
    """`[[actuator]]`: one SMA wire, its limits and its controller."""

    name: Name = Field(
        description="Unique name, [A-Za-z0-9_-]; the MCAP topics are /sma/NAME/state and "
        "/sma/NAME/control, and the CLI addresses the wire by it."
    )
    model: PathValue | None = Field(
        None,
        description="Model file (JSON, from `smactl identify`/`smactl fit`). Default: the "
        "built-in model of the simulated wire.",
    )
    input: InputKind | None = Field(
        None,
        description='What the driver is commanded: "current" (A, a current source), "voltage" '
        '(V across the wire), "pwm" (a duty 0..1 of supply_v) or "power" (W). Unset: what the '
        "model file records (current for model files before input kinds).",
    )
    supply_v: Number | None = Field(
        None,
        gt=0.0,
        le=HARD_MAX_VOLTAGE_V,
        description="Supply voltage of a pwm input (V); unset: the model file's.",
    )
    u_min: Number | None = Field(
        None,
        ge=0.0,
        description="Lowest command in the input's own unit (A, V, duty or W); for the current "
        "input the same as u_min_a. Needed for every input but current.",
    )
    u_max: Number | None = Field(
        None,
        gt=0.0,
        description="Highest command ever sent, in the input's own unit, > u_min, at most 6.5 A, "
        "100 V, a duty of 1 or 200 W. Needed for every input but current.",
    )
    u_min_a: Number = Field(
        0.15,
        ge=0.0,
        le=HARD_MAX_CURRENT_A,
        description="Lowest current the controller commands (A, current input only); the "
        "thesis's 150 mA.",
    )
    u_max_a: Number = Field(
        0.5,
        validate_default=True,
        gt=0.0,
        le=HARD_MAX_CURRENT_A,
        description="Highest current ever commanded (A, current input only), > u_min_a, <= "
        f"{HARD_MAX_CURRENT_A}.",
    )
    strain_min: Number = Field(
        0.0,
        ge=-STRAIN_LIMIT,
        le=STRAIN_LIMIT,
        description="Lowest strain setpoint accepted (fraction: 0.01 = 1 %).",
    )
    strain_max: Number = Field(
        0.05,
        validate_default=True,
        ge=-STRAIN_LIMIT,
        le=STRAIN_LIMIT,
        description="Highest strain setpoint accepted (fraction), > strain_min.",
    )
    setpoint: Number | None = Field(
        None,
        description="Strain setpoint at start-up; unset: the wire idles at zero current until "
        "the first `smactl set`/`smactl traj`.",
    )
    temp_max_c: Number = Field(
        120.0,
        gt=0.0,
        le=HARD_MAX_TEMPERATURE_C,
        description="The wire's temperature limit (C): a *measured* temperature above it (where "
        "the DAQ measures one) puts the actuator in its safe state (zero current), and so does "
        "the *estimated* temperature above temp_max_c - temp_margin_c.",
    )
    temp_margin_c: Number = Field(
        15.0,
        ge=0.0,
        le=100.0,
        description="How far below temp_max_c the estimated temperature is cut (C): a fitted "
        "thermal model can be wrong (docs/daemon.md says how far it was seen off); must leave "
        "the cut above 0 C.",
    )
    clear_ramp_s: Number = Field(
        1.0,
        ge=0.0,
        le=600.0,
        description="After `smactl clear`, the highest current ramps from 0 to u_max_a over this "
        "long (s) from the first period the wire is driven again; 0: no ramp.",
    )
    stale_timeout_s: Number | None = Field(
        None,
        gt=0.0,
        le=MAX_STALE_TIMEOUT_S,
        description="A measurement older than this (s) is stale and puts the actuator in its "
        f"safe state. Default: 3 control periods; must be >= one period and <= "
        f"{MAX_STALE_TIMEOUT_S:g} s.",
    )
    frozen_timeout_s: Number | None = Field(
        None,
        gt=0.0,
        le=3600.0,
        description="Bit-identical measurements (strain, current, voltage) for longer than this "
        "(s) mean a frozen sensor and put the actuator in its safe state. Unset: not checked; "
        "set it for a noisy analogue channel, where repeats are implausible, not for a "
        "quantised one.",
    )
    resistance_min_ohm: Number | None = Field(
        None,
        gt=0.0,
        le=1e4,
        description="Lowest plausible measured wire resistance V/I (ohm), where the DAQ measures "
        "both; below it (a short) the actuator goes to its safe state. Unset: not checked.",
    )
    resistance_max_ohm: Number | None = Field(
        None,
        gt=0.0,
        le=1e4,
        description="Highest plausible measured wire resistance V/I (ohm); above it (an open wire, "
        "a loose lead) the actuator goes to its safe state. Unset: not checked.",
    )
    response_timeout_s: Number | None = Field(
        None,
        gt=0.0,
        le=600.0,
        description="Heater check: while driven, a wire whose measured strain does not follow "
        "the model's expected change (at least response_min_strain) for this long (s) is not "
        "responding (an open heater, a loose sensor): safe state. Unset: not checked. Set it "
        "to a few times the wire's thermal time constant once the model fits the wire.",
    )
    response_min_strain: Number = Field(
        0.003,
        gt=0.0,
        le=0.1,
        description="The smallest expected strain change the heater check judges (fraction); a "
        "response moves at least 0.6 of it, so set it well above the strain channel's noise.",
    )
    mode: Mode = Field(
        "mpc",
        description='Controller at start-up: "mpc" (ANPMPC), "pid" (the baseline) or '
        '"open-loop" (the current is commanded directly).',
    )
    mpc: dict[String, Scalar] = Field(
        default_factory=dict,
        description="`[actuator.mpc]`: MPC settings, passed to the core which validates them "
        '(e.g. preset = "thesis", n2, nu, lambda, mu0, max_iter).',
    )
    ekf: dict[String, Scalar] = Field(
        default_factory=dict,
        description="`[actuator.ekf]`: adaptive-model (iterated EKF) settings, passed to the core "
        "(e.g. enabled, q, r, iterations).",
    )
    pid: dict[String, Scalar] = Field(
        default_factory=dict,
        description="`[actuator.pid]`: PID baseline gains, passed to the core (e.g. kp, ki, kd).",
    )
    correction: dict[String, Scalar] = Field(
        default_factory=dict,
        description="`[actuator.correction]`: the output correction and the lost-model test, "
        'passed to the core (e.g. mode = "trend", lost_window = 300, lost_ratio = 4.0).',
    )
    latency_compensation: bool = Field(
        True,
        description="Advance a late strain reading (a camera's frame, its `latency_s`) over its "
        "delay by the model's predicted change (docs/camera.md); false: take it as the strain "
        "now. No effect where the latency is not known (every other sensor).",
    )

    def estimate_limit_c(self) -> float:
        """Where the estimated temperature is cut: `temp_max_c - temp_margin_c`."""
        return self.temp_max_c - self.temp_margin_c

    @field_validator("temp_margin_c")
    @classmethod
    def _leaves_a_limit(cls, value: float, info: ValidationInfo) -> float:
        high = info.data.get("temp_max_c")
        if high is not None and not value < high:
            raise ValueError(f"must be below temp_max_c ({high}): the estimate's cut is above 0 C")
        return value

    def resistance_band(self) -> tuple[float, float] | None:
        """`(resistance_min_ohm, resistance_max_ohm)`, an unset end open; None if neither."""
        if self.resistance_min_ohm is None and self.resistance_max_ohm is None:
            return None
        low = self.resistance_min_ohm if self.resistance_min_ohm is not None else 0.0
        high = self.resistance_max_ohm if self.resistance_max_ohm is not None else math.inf
        return (low, high)

    @field_validator("model")
    @classmethod
    def _model_file(cls, value: Path | None, info: ValidationInfo) -> Path | None:
        return None if value is None else _existing_file(value, info)

    @field_validator(*_ABOVE)
    @classmethod
    def _above_minimum(cls, value: float | None, info: ValidationInfo) -> float | None:
        key = _ABOVE[info.field_name or ""]
        low = info.data.get(key)
        if value is not None and low is not None and not value > low:
            raise ValueError(f"must be greater than {key} ({low})")
        return value

    @field_validator("stale_timeout_s")
    @classmethod
    def _at_least_a_period(cls, value: float | None, info: ValidationInfo) -> float | None:
        period = (info.context or {}).get("period_s")
        if value is not None and period is not None and value < period:
            raise ValueError(_stale_reason(period))
        return value

    @field_validator("setpoint")
    @classmethod
    def _in_range(cls, value: float | None, info: ValidationInfo) -> float | None:
        low, high = info.data.get("strain_min"), info.data.get("strain_max")
        if value is not None and low is not None and high is not None:
            if not low <= value <= high:
                raise ValueError(f"must be within [strain_min, strain_max] = [{low}, {high}]")
        return value

    @model_validator(mode="after")
    def _limits_of_the_input(self) -> ActuatorConfig:
        kind = self.input or "current"
        unit, ceiling = INPUT_UNITS[kind]
        amps = {"u_min_a", "u_max_a"} & self.model_fields_set
        if self.input not in (None, "current") and amps:
            raise ValueError(
                f"{' and '.join(sorted(amps))} are the current input's limits; a {kind} input "
                f"sets u_min and u_max (in {unit})"
            )
        if {"u_min", "u_max"} & self.model_fields_set and amps:
            raise ValueError("set u_min/u_max or u_min_a/u_max_a, not both")
        # With the model's input (unset here) its ceiling is checked once the model is read.
        if self.input is not None and self.u_max is not None and self.u_max > ceiling:
            raise ValueError(f"u_max = {self.u_max}: at most {ceiling} {unit} for a {kind} input")
        if (self.u_min is None) != (self.u_max is None):
            raise ValueError("set both u_min and u_max (or neither, for the current input)")
        if self.supply_v is not None and self.input not in (None, "pwm"):
            raise ValueError(f"supply_v = {self.supply_v}: only a pwm input has a supply voltage")
        return self

    def limits(self) -> tuple[float, float]:
        """`(u_min, u_max)` in the input's unit: u_min/u_max when set, else u_min_a/u_max_a."""
        if self.u_min is not None and self.u_max is not None:
            return (self.u_min, self.u_max)
        return (self.u_min_a, self.u_max_a)

    def limit_unit(self) -> str:
        """The unit of `limits()` as far as the config says: the input's ("A" unset with
        u_min_a/u_max_a), else "in the input's unit" (the model file's input)."""
        if self.input is not None:
            return INPUT_UNITS[self.input][0]
        return "A" if self.u_min is None else "(the input's unit)"

    def current_in_range(self, command: float) -> bool:
        """Whether an open-loop command (in the input's unit) is within the limits."""
        low, high = self.limits()
        return low <= command <= high

    def strain_in_range(self, strain: float) -> bool:
        """Whether a strain setpoint is within [strain_min, strain_max]."""
        return self.strain_min <= strain <= self.strain_max


class SensorConfig(_Section):
    """`[[sensor]]`: one Nitinol force-sensor channel (a sensorized shaft, four half bridges)."""

    name: Name = Field(
        description="Unique name, [A-Za-z0-9_-]; forces are logged on /sensor/NAME/force."
    )
    calibration: PathValue | None = Field(
        None,
        description="Calibration file (JSON, from `smactl sensor calibrate`: the bridges, the "
        "2 x 4 matrix T of (3.11), the no-load offsets, optionally the warm-up drift model); "
        "read and checked at start and on every reload. Unset: the bridge voltages are logged, "
        "forces and strains null.",
    )
    switched_on_s: Number = Field(
        0.0,
        ge=0.0,
        le=MAX_SWITCHED_ON_S,
        description="How long the bridge excitation had been on when the DAQ was opened (s): "
        "the drift model's thermal state at start (0: switched on with the daemon, a cold "
        "start; the sim backend's shaft option t_on_s is the same quantity; at most 1e9 s).",
    )

    @field_validator("calibration")
    @classmethod
    def _calibration_file(cls, value: Path | None, info: ValidationInfo) -> Path | None:
        return None if value is None else _existing_file(value, info)


def _existing_file(value: Path, info: ValidationInfo) -> Path:
    path = _resolve(value, info)
    try:
        found = path.is_file()
    except OSError as err:  # a name too long, a loop of links: is_file raises those
        raise ValueError(f"cannot use {path}: {err.strerror or err}") from None
    if not found:
        raise ValueError(f"file not found: {path}")
    return path


class Config(_Section):
    """The whole validated config. Build it with `load_config` (file) or directly (code)."""

    daemon: DaemonConfig = Field(default_factory=DaemonConfig, description="`[daemon]`")
    daq: DaqConfig = Field(default_factory=DaqConfig, description="`[daq]`")
    actuator: list[ActuatorConfig] = Field(
        default_factory=list, description="`[[actuator]]`, one per wire"
    )
    sensor: list[SensorConfig] = Field(
        default_factory=list, description="`[[sensor]]`, one per force-sensor channel"
    )

    _source: Path | None = PrivateAttr(None)
    _text: str | None = PrivateAttr(None)

    @model_validator(mode="after")
    def _whole(self) -> Config:
        problems = cross_check(
            self.daemon.period_s, list(enumerate(self.actuator)), list(enumerate(self.sensor))
        )
        if problems:
            raise ValueError("; ".join(str(p) for p in problems))
        for act in self.actuator:
            if act.stale_timeout_s is None:
                act.stale_timeout_s = 3.0 * self.daemon.period_s
        return self

    def set_file(self, source: Path, text: str) -> None:
        """Record the file this config was read from and its exact text (`load_config`)."""
        self._source = source
        self._text = text

    @property
    def source(self) -> Path | None:
        """The file this config was loaded from (None when built in code)."""
        return self._source

    @property
    def text(self) -> str | None:
        """The exact text of that file (attached to every MCAP log)."""
        return self._text

    def actuator_names(self) -> list[str]:
        """The actuators' names, in file order."""
        return [a.name for a in self.actuator]

    def sensor_names(self) -> list[str]:
        """The sensor channels' names, in file order."""
        return [s.name for s in self.sensor]

    def get_actuator(self, name: str) -> ActuatorConfig | None:
        """The actuator called `name`, or None."""
        return next((a for a in self.actuator if a.name == name), None)


def cross_check(
    period_s: float | None,
    actuators: Sequence[tuple[int, Any]],
    sensors: Sequence[tuple[int, Any]],
) -> list[Problem]:
    """The checks that involve more than one table: unique names (on whatever name each table
    has, valid or not) and stale timeouts of at least one period."""
    problems: list[Problem] = []
    for kind, items in (("actuator", actuators), ("sensor", sensors)):
        seen: dict[str, int] = {}
        for i, item in items:
            name = item.get("name") if isinstance(item, Mapping) else item.name
            if not isinstance(name, str):
                continue
            if name in seen:
                problems.append(
                    Problem(
                        f"{kind}[{i}].name",
                        name,
                        f"duplicate {kind} name (also {kind}[{seen[name]}])",
                    )
                )
            else:
                seen[name] = i
    if period_s is not None:
        for i, act in actuators:
            if isinstance(act, ActuatorConfig) and act.stale_timeout_s is not None:
                if act.stale_timeout_s < period_s:
                    problems.append(
                        Problem(
                            f"actuator[{i}].stale_timeout_s",
                            act.stale_timeout_s,
                            _stale_reason(period_s),
                        )
                    )
    return problems


def _stale_reason(period_s: float) -> str:
    return f"must be at least one period (daemon.period_s = {period_s})"
