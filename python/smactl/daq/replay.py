"""`replay`: a recorded MCAP log as the DAQ (SPEC section 5), so that the daemon (or any
`ControlLoop`) can be exercised end to end on real recorded data.

What comes back: per actuator, the recorded measurements of `/sma/NAME/state` (`strain`,
`current_a`, `voltage_v` and, from a simulated plant, `strain_true`, `temperature_true_c`); per
sensor channel, the recorded bridge samples of `/sensor/NAME/force` (`volts`, and
`reference_n` when logged). Each recorded period's `t` is taken as its reading's time; a
`read()` at backend time `t` returns, per actuator, the latest recorded sample at or before
`t` (within `ALIGN_S`, so that two sums of the same periods that differ in the last bit still
align), and per sensor channel every sample recorded since the previous read.

This is *open-loop data replay*: the recorded wire does not respond to commands. `command()`
only records what was commanded (`commands`, `diagnostics()`); the recorded strain comes back
whatever the new controller asks for. The recorded `current_a`/`voltage_v` (and so the
resistance V/I the controller uses) are the recording's, not the new commands'.

Clocks (`speed`):

- `"fast"` (default, `hardware = False`): backend time moves only through `advance(dt)`, as
  with `sim`; a bare `ControlLoop` runs it as fast as the CPU allows, and
  the daemon (which paces simulated backends in real time too) reads the recording at exactly
  its own periods, deterministically.
- `"recorded"` (`hardware = True`): samples are released on the monotonic clock at their
  recorded times relative to `open()`; a number `s > 0` plays the recording `s` times as fast.

`start_s` skips the recording's first seconds: recorded time `start_s` is backend time 0.

When the recording runs out (`at_end`): `"stale"` (default) keeps returning each actuator's
last sample with its recorded time, so it ages and the loop's stale-sensor check puts every
actuator in its safe state (zero current, fault `sensor_stale`) after `stale_timeout_s`, while
the daemon keeps running; `"error"` makes `read()` raise `DaqError("recording ended at t = ...")`
once backend time passes the last recorded sample (fault `daq_error` on every actuator, the
daemon unhealthy: no watchdog). `diagnostics()["ended"]` says whether it happened.

Not replayed: a reading's own age in the recording (not logged: a reading that was stale in
the recording is fresh here), and the recorded commands (they are the recording's outputs).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from smactl.daq.base import ActuatorSample, BridgeSample, DaqError, Sample
from smactl.runlog import MCAP_MAGIC, RunData, RunLogError

#: A sample recorded up to this long (s) after the backend's time still counts as due: the
#: recording's times and the backend's are sums of the same periods, possibly in another order.
ALIGN_S = 1e-6
#: The `/sma/NAME/state` keys read back, in `ActuatorSample`'s order after `t`.
MEASURED_KEYS: tuple[str, ...] = (
    "strain",
    "current_a",
    "voltage_v",
    "strain_true",
    "temperature_true_c",
    "temperature_measured_c",
)
_SENSOR_PREFIX, _SENSOR_SUFFIX = "/sensor/", "/force"


def check_log_file(path: Path) -> Path:
    """`path` if it is a readable file starting with the MCAP magic; ValueError saying why."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except FileNotFoundError:
        raise ValueError(f"no such file: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"{path} is a directory, not a log file") from None
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or e}") from None
    if head != MCAP_MAGIC:
        raise ValueError(f"{path} is not an MCAP file (it starts with {head[:8]!r})")
    return path


class ReplayOptions(BaseModel):
    """`[daq.options]` of the `replay` backend."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    log: Path = Field(
        description="The MCAP log to replay (a smactl daemon, sim or demo log); a relative path "
        "is relative to the daemon's working directory"
    )
    speed: Literal["recorded", "fast"] | float = Field(
        "fast",
        description='"fast": time advanced by the caller (hardware = false); "recorded": the '
        "recorded times on the wall clock (hardware = true); a number: that many times faster "
        "than recorded, on the wall clock",
    )
    start_s: float = Field(0.0, ge=0.0, description="Recorded time that becomes backend time 0")
    at_end: Literal["stale", "error"] = Field(
        "stale",
        description='When the recording runs out: "stale" (the last readings age: the loop '
        'zeroes the currents as stale sensors) or "error" (read() raises DaqError)',
    )
    actuators: dict[str, str] = Field(
        default_factory=dict,
        description="Actuator name in the config -> its name in the log (default: the same)",
    )
    sensors: dict[str, str] = Field(
        default_factory=dict,
        description="Sensor channel name in the config -> its name in the log (default: same)",
    )

    @field_validator("log")
    @classmethod
    def _log_file(cls, value: Path) -> Path:
        return check_log_file(value)

    @field_validator("speed", mode="plain")
    @classmethod
    def _speed(cls, value: Any) -> str | float:
        # One message for the union (pydantic would report each member's failure apart).
        if value in ("recorded", "fast"):
            return str(value)
        if isinstance(value, int | float) and not isinstance(value, bool):
            if math.isfinite(value) and value > 0:
                return float(value)
        raise ValueError('must be "recorded", "fast" or a finite number > 0 (a speed-up)')


@dataclass(frozen=True)
class _Track:
    """One actuator's recording: backend times (sorted) and the measurements per row."""

    source: str
    t: np.ndarray
    columns: tuple[np.ndarray, ...]

    def at(self, i: int) -> ActuatorSample:
        return ActuatorSample(float(self.t[i]), *(float(c[i]) for c in self.columns))


@dataclass(frozen=True)
class _Bridge:
    """One sensor channel's recording: backend times (sorted) and the samples."""

    source: str
    t: np.ndarray
    samples: tuple[BridgeSample, ...]


def _float(v: Any) -> float:
    if v is None or isinstance(v, bool | str):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _floats(v: Any) -> tuple[float, ...]:
    return tuple(_float(x) for x in v) if isinstance(v, list | tuple) else ()


class ReplayBackend:
    """A recorded log behind the `DaqBackend` interface (see the module docstring).

    Built by the daemon as `ReplayBackend(**options)` from `[daq.options]`, validated by
    `ReplayBackend.Options`. The log is read once, here (`DaqError` for a missing file, a file
    that is not MCAP or not a smactl run log); `open()` picks the actuators and sensors.
    `clock` (monotonic seconds) paces the recorded speeds.
    """

    Options = ReplayOptions
    hardware: bool

    def __init__(
        self,
        log: str | Path,
        *,
        speed: str | float = "fast",
        start_s: float = 0.0,
        at_end: str = "stale",
        actuators: Mapping[str, str] | None = None,
        sensors: Mapping[str, str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if speed == "fast":
            self.rate: float | None = None
        elif speed == "recorded":
            self.rate = 1.0
        elif isinstance(speed, int | float) and not isinstance(speed, bool):
            if not (math.isfinite(speed) and speed > 0):
                raise DaqError(f"replay: speed must be a finite number > 0, got {speed!r}")
            self.rate = float(speed)
        else:
            raise DaqError(f'replay: speed must be "fast", "recorded" or a number, got {speed!r}')
        if at_end not in ("stale", "error"):
            raise DaqError(f'replay: at_end must be "stale" or "error", got {at_end!r}')
        if not (math.isfinite(start_s) and start_s >= 0.0):
            raise DaqError(f"replay: start_s must be a finite number >= 0, got {start_s!r}")
        self.hardware = self.rate is not None
        self.at_end = at_end
        self.start_s = float(start_s)
        self.actuator_map = dict(actuators or {})
        self.sensor_map = dict(sensors or {})
        self._clock = clock
        self.path = Path(log)
        try:
            check_log_file(self.path)
            self.run = RunData.from_mcap(self.path)
        except (RunLogError, ValueError, OSError) as e:  # each message names the file
            raise DaqError(f"replay: log: {e}") from e
        if not self.run.actuators:
            topics = sorted({*self.run.other, *(["/loop"] if len(self.run.loop["t"]) else [])})
            raise DaqError(
                f"replay: {self.path} is not a smactl run log: no /sma/NAME/state topic "
                f"(topics: {topics or 'none'}; {self.run.recovered.message})"
            )
        self.log_actuators = sorted(self.run.actuators)
        self.log_sensors = sorted(
            topic[len(_SENSOR_PREFIX) : -len(_SENSOR_SUFFIX)]
            for topic in self.run.other
            if topic.startswith(_SENSOR_PREFIX) and topic.endswith(_SENSOR_SUFFIX)
        )
        self.recorded_end_s = self._recorded_end()
        if self.start_s > self.recorded_end_s:
            raise DaqError(
                f"replay: start_s = {self.start_s:g} is past the end of the recording "
                f"(its last sample is at t = {self.recorded_end_s:.3f} s in {self.path})"
            )
        self._tracks: dict[str, _Track] = {}
        self._bridges: dict[str, _Bridge] = {}
        self._cursor: dict[str, int] = {}
        self._commands: dict[str, float] = {}
        self._t = 0.0
        self._t0 = 0.0
        self._end = math.inf
        self._ended_at: float | None = None
        self._state = "new"

    # ---- DaqBackend ---------------------------------------------------------------------

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Picks each actuator's and sensor channel's recording (by `actuators`/`sensors`
        mapping, else by name); `DaqError` naming what the log has if one is not there."""
        if self._state != "new":
            raise DaqError(f"replay: open() called on a backend that is {self._state}")
        for kind, names, mapping in (
            ("actuator", list(actuators), self.actuator_map),
            ("sensor", list(sensors), self.sensor_map),
        ):
            if len(set(names)) != len(names):
                raise DaqError(f"replay: duplicate {kind} names in {names}")
            stray = sorted(set(mapping) - set(names))
            if stray:
                raise DaqError(
                    f"replay: {kind}s mapping names {stray}, which are not opened ({names})"
                )
        tracks = {name: self._track(name) for name in actuators}
        bridges = {name: self._bridge(name) for name in sensors}
        self._tracks, self._bridges = tracks, bridges
        # The first read returns every earlier sensor sample (from start_s on, if given).
        self._cursor = {
            name: 0 if self.start_s == 0.0 else int(np.searchsorted(b.t, -ALIGN_S, "left"))
            for name, b in bridges.items()
        }
        self._commands = dict.fromkeys(actuators, 0.0)
        ends = [float(tr.t[-1]) for tr in tracks.values() if len(tr.t)]
        ends += [float(b.t[-1]) for b in bridges.values() if len(b.t)]
        self._end = max(ends) if ends else -math.inf
        self._t = 0.0
        self._t0 = self._clock()
        self._state = "open"

    def read(self) -> Sample:
        """The latest recorded sample per actuator at or before the backend's time, and the
        sensor samples since the previous read; after the end, see `at_end`."""
        self._check_open()
        if self.rate is not None:
            self._t = (self._clock() - self._t0) * self.rate
        now = self._t
        if now > self._end + ALIGN_S:
            if self._ended_at is None:
                self._ended_at = now
            if self.at_end == "error":
                raise DaqError(
                    f"replay: recording ended at t = {self._end + self.start_s:.3f} s of "
                    f"{self.path} (backend time {self._end:.3f} s, now {now:.3f} s)"
                )
        due = now + ALIGN_S
        acts = {}
        for name, tr in self._tracks.items():
            i = int(np.searchsorted(tr.t, due, "right")) - 1
            if i >= 0:
                acts[name] = tr.at(i)
        sensors: dict[str, list[BridgeSample]] = {}
        for name, b in self._bridges.items():
            lo = self._cursor[name]
            hi = max(lo, int(np.searchsorted(b.t, due, "right")))
            sensors[name] = list(b.samples[lo:hi])
            self._cursor[name] = hi
        return Sample(t=now, actuators=acts, sensors=sensors)

    def command(self, currents: Mapping[str, float]) -> None:
        """Records the commanded currents; the recording does not respond to them."""
        self._check_open()
        unknown = sorted(set(currents) - set(self._tracks))
        if unknown:
            raise DaqError(f"replay: command for unknown actuator(s) {unknown}")
        for name, current in currents.items():
            self._commands[name] = float(current)

    def advance(self, dt: float) -> None:
        """Fast: moves backend time forward by `dt`. Recorded speeds: does nothing."""
        self._check_open()
        if self.rate is not None:
            return
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"replay: advance(dt) needs a finite dt >= 0, got {dt}")
        self._t += dt

    def close(self) -> None:
        """Zeroes the recorded commands; safe to call twice."""
        self._commands = dict.fromkeys(self._commands, 0.0)
        self._state = "closed"

    # ---- extras ---------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Backend time since `open()` (s): recorded time minus `start_s`."""
        return self._t

    @property
    def end_s(self) -> float:
        """Backend time of the last recorded sample of the opened actuators and sensors."""
        return self._end

    @property
    def ended(self) -> bool:
        """Whether a read came after the end of the recording."""
        return self._ended_at is not None

    @property
    def commands(self) -> dict[str, float]:
        """The last current commanded per actuator (A), zero after `close()`."""
        return dict(self._commands)

    def diagnostics(self) -> dict[str, Any]:
        """For `smactl status`: the log, the clock, how far the replay is, the commands."""
        return {
            "log": str(self.path),
            "speed": "fast" if self.rate is None else self.rate,
            "t": self._t,
            "recorded_t": self._t + self.start_s,
            "end_s": self._end,
            "ended": self.ended,
            "at_end": self.at_end,
            "commands": dict(self._commands),
        }

    # ---- internals ------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._state != "open":
            raise DaqError(f"replay: backend is {self._state}, not open")

    def _recorded_end(self) -> float:
        ends = [-math.inf]
        for a in self.run.actuators.values():
            t = a.t[np.isfinite(a.t)]
            if len(t):
                ends.append(float(t.max()))
        for topic, msgs in self.run.other.items():
            if topic.startswith(_SENSOR_PREFIX) and topic.endswith(_SENSOR_SUFFIX):
                ends += [t for t in (_float(m.get("t")) for m in msgs) if math.isfinite(t)]
        return max(ends)

    def _not_in_log(self, kind: str, source: str, name: str, rest: str) -> DaqError:
        """The error for a channel `source` (looked up as `name`) that the log lacks; `rest`
        says what the log has instead."""
        via = f" (mapped from {name!r})" if source != name else ""
        return DaqError(f"replay: {kind} {source!r}{via} is not in {self.path}{rest}")

    def _track(self, name: str) -> _Track:
        source = self.actuator_map.get(name, name)
        a = self.run.actuators.get(source)
        if a is None:
            raise self._not_in_log(
                "actuator",
                source,
                name,
                f"; the log has {self.log_actuators} (map names with [daq.options] actuators = "
                f'{{ {name} = "..." }})',
            )
        s = a.state
        # Only periods whose state message was logged (a cut log may hold a lone control).
        keep = np.isfinite(s["t"]) & (s["mode"] != "")
        order = np.argsort(s["t"][keep], kind="stable")
        t = s["t"][keep][order] - self.start_s
        cols = tuple(
            np.ascontiguousarray(
                s[k][keep][order] if k in s else np.full(len(t), np.nan), dtype=np.float64
            )
            for k in MEASURED_KEYS
        )
        return _Track(source, t, cols)

    def _bridge(self, name: str) -> _Bridge:
        source = self.sensor_map.get(name, name)
        msgs = self.run.other.get(f"{_SENSOR_PREFIX}{source}{_SENSOR_SUFFIX}")
        if msgs is None:
            raise self._not_in_log(
                "sensor channel",
                source,
                name,
                f" (no {_SENSOR_PREFIX}{source}{_SENSOR_SUFFIX}); the log has sensor channels "
                f"{self.log_sensors} (map names with [daq.options] sensors)",
            )
        rows = [(_float(m.get("t")), m) for m in msgs]
        rows = sorted((r for r in rows if math.isfinite(r[0])), key=lambda r: r[0])
        t = np.array([r[0] for r in rows], dtype=np.float64) - self.start_s
        samples = tuple(
            BridgeSample(
                float(tb),
                _floats(m.get("volts")),
                _floats(m.get("reference_n")),
            )
            for tb, (_, m) in zip(t.tolist(), rows, strict=True)
        )
        return _Bridge(source, t, samples)
