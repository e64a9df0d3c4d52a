"""The fault matrix's rig (`test_fault_matrix`): one actuator driven through the `fault` backend
built from a config, as the daemon builds it (`load_config`, `prepare_all`, `create_backend`,
a latching `ControlLoop`), logging to a real MCAP file; clears go through the daemon's own
command path (`Commands`), so they are logged on `/events` as the daemon logs them.

Two inner backends: the simulated wire on simulated time (the loop's clock is the fault
backend's, so a run of seconds takes a fraction of one), and the CAN backend against the device
emulator on a python-can `virtual` bus in real time, paced on absolute deadlines as the daemon
paces it, with the emulator's applied current sampled at the start of every period.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daemon_helpers import make_config
from daemon_logs import events, only_log, validate_all
from smactl.config.load import load_config
from smactl.config.schema import Config
from smactl.daq.emulator import DeviceEmulator, WireParams
from smactl.daq.fault import FaultBackend
from smactl.daq.plugins import check_config, create_backend
from smactl.loop.control import commands as cmds
from smactl.loop.daemon.commands import Commands
from smactl.loop.daemon.prepare import prepare_all
from smactl.mcaplog import McapLogger, read_log, run_log_path, run_metadata
from smactl.runner import ControlLoop

#: The control period of every row (s), on both backends.
TS = 0.02
#: The emulated wire: ten times faster than the real one (test_can's), so a row lasts seconds,
#: contracting where the package's model has its heating branch (81-111 C), so that the model's
#: expectation (the heater check's) fits it on the way up.
FAST_WIRE = WireParams(heat_capacity_j_per_k=0.03166 * 0.8368 / 10, t_mid_c=97.0, width_c=5.0)
#: The package's model of the wire, which the emulated wire is made of (without h2 and the latent
#: heat); the CAN rows' model is it with the emulated wire's tenth of the mass.
MODEL = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"
#: The emulated strain's noise (RMS): a real channel's, so a frozen one can be told apart.
STRAIN_NOISE = 2e-4
#: The emulator's heartbeat timeout (ms) and the host's heartbeat period in the CAN rows.
DEVICE_TIMEOUT_MS = 100
HEARTBEAT_S = TS


@dataclass
class Rig:
    """One row being run: the loop, its fault backend, its log, and what was recorded."""

    loop: ControlLoop
    daq: FaultBackend
    log: McapLogger
    log_dir: Path
    commands: Commands
    config: Config
    #: The actuator's model file.
    model: Path
    emulator: DeviceEmulator | None = None
    #: Per period: the fault kinds active at its read or its command.
    active: list[tuple[str, ...]] = field(default_factory=list)
    #: Per period (CAN): the emulator's applied current when the period began.
    device_a: list[float] = field(default_factory=list)
    #: Per clear attempt: (the period after which it was applied, refused?).
    clears: list[tuple[int, bool]] = field(default_factory=list)
    #: Per period: the loop's clock when its read returned (what the reading checks judge
    #: ages by, a few microseconds before them).
    read_at: list[float] = field(default_factory=list)
    #: Per period: what the DAQ returned for the actuator (its reading's time and measured
    #: values; nan and () without a reading), to find the last reading that moved.
    readings: list[tuple[float, tuple[float, ...]]] = field(default_factory=list)
    tap: ClockTap | None = None
    _next: float = math.nan

    @property
    def k(self) -> int:
        """The number of periods run."""
        return len(self.active)

    def period(self) -> None:
        """One period (real time: at its deadline, missed deadlines skipped)."""
        if self.daq.hardware:
            now = time.monotonic()
            if not math.isfinite(self._next):
                self._next = now
            if self._next > now:
                time.sleep(self._next - now)
            self._next = max(self._next + TS, time.monotonic() - TS / 2)
        if self.emulator is not None:
            self.emulator.sync()  # the frames sent so far taken, however loaded the machine
            self.device_a.append(self.emulator.state(0)[0])
        if self.tap is not None:
            self.tap.calls.clear()
        self.loop.period()
        if self.tap is not None:  # the read's start and end are the period's first two calls
            self.read_at.append(self.tap.calls[min(1, len(self.tap.calls) - 1)])
        sample = self.loop.last_sample
        a = sample.actuators.get("w") if sample is not None else None
        self.readings.append(
            (math.nan, ()) if a is None else (a.t, (a.strain, a.current_a, a.voltage_v))
        )
        # At its read or its command: a fault that began between them acts on this period.
        self.active.append(
            tuple(dict.fromkeys(self.daq.last_active + self.daq.last_command_active))
        )
        self.loop.advance(TS)

    def run_for(self, seconds: float) -> None:
        """Periods for `seconds` of the schedule's time."""
        self.run_to(self.daq.elapsed() + seconds)

    def run_to(self, t: float) -> None:
        """Periods until the schedule's time (from the backend's `open`) reaches `t`: a fault
        that starts at `t` begins in the last of them at the earliest (in real time the rig
        starts after `open`, so `run_for(t)` would run on into the fault unwatched)."""
        while self.daq.elapsed() < t - 1e-9:
            self.period()

    def run_until(self, done: Callable[[], bool], limit_s: float) -> None:
        """Periods until `done()` (or `limit_s` of the schedule's time)."""
        end = self.daq.elapsed() + limit_s
        while not done() and self.daq.elapsed() < end:
            self.period()

    def clear(self, reason: str) -> bool:
        """`smactl clear w --reason REASON` as the daemon applies it; whether it was accepted."""
        self.commands.apply(cmds.ClearCommand("w", reason, uid=0), self.config)
        ok = bool(self.commands.clears["w"]["ok"])
        self.clears.append((self.k, not ok))
        return ok

    def set(self, **what: float) -> None:
        """A new reference: `strain` (closed loop) or `current_a` (open loop)."""
        if "strain" in what:
            self.loop.set_setpoint("w", what["strain"])
        if "current_a" in what:
            self.loop.set_open_loop("w", what["current_a"])

    def close(self) -> Any:
        """Zero, close the DAQ and the log (as the daemon shuts down); the log read back
        (validated)."""
        with contextlib.suppress(Exception):  # a DAQ that is gone cannot take it
            self.daq.command({"w": 0.0})
        self.daq.close()
        if self.emulator is not None:
            time.sleep(0.02)
            self.emulator.stop()
            assert self.emulator.error is None, self.emulator.error
        stats = self.log.close()
        assert stats["dropped"] == 0 and not stats["error"], stats
        log = read_log(only_log(self.log_dir))
        assert log.complete
        validate_all(log)
        return log


class ClockTap:
    """The loop's clock, noting each value it gives within a period."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.calls: list[float] = []

    def __call__(self) -> float:
        now = self.clock()
        self.calls.append(now)
        return now


def fast_model(path: Path) -> Path:
    """The package's model with a tenth of the wire's mass: the model of `FAST_WIRE`."""
    doc = json.loads(MODEL.read_text())
    doc["thermal"]["mass_g"] /= 10
    doc["provenance"] = {"source": "tests/fault_rig.py: the package's model, mass / 10"}
    path.write_text(json.dumps(doc))
    return path


def build(
    tmp_path: Path,
    backend: str,
    faults: Sequence[Mapping[str, Any]],
    actuator: Mapping[str, Any],
) -> Rig:
    """A rig: the config written and checked as `smactl config check` does, the backend built
    from it and opened, the loop latching as in the daemon."""
    emulator = None
    if backend == "can":
        bus = f"smactl-matrix-{uuid.uuid4().hex}"
        emulator = DeviceEmulator(
            "virtual", bus, channels=1, period_s=0.01, wire=FAST_WIRE, strain_noise=STRAIN_NOISE
        )
        emulator.start()
        actuator = {"model": fast_model(tmp_path / "fast.json"), **actuator}
        inner: dict[str, Any] = {
            "inner": "can",
            "inner_options": {
                "interface": "virtual",
                "channel": bus,
                "heartbeat_s": HEARTBEAT_S,
                "device_timeout_ms": DEVICE_TIMEOUT_MS,
            },
        }
    else:
        inner = {"inner": "sim", "inner_options": {"seed": 11}}
    path = make_config(
        tmp_path / "c.toml",
        socket_path=tmp_path / "s.sock",
        log_dir=tmp_path / "logs",
        backend="fault",
        options={**inner, "faults": list(faults)},
        period_s=TS,
        actuators=[{"name": "w", **actuator}],
    )
    check_config(path)
    config = load_config(path)
    prepared, _ = prepare_all(config)
    daq = create_backend(config.daq.backend, config.daq.options)
    assert isinstance(daq, FaultBackend)
    log_dir = tmp_path / "logs"
    log = McapLogger(run_log_path(log_dir), run=run_metadata("fault", period_s=TS))
    daq.open(["w"])
    tap = ClockTap(daq.clock)
    loop = ControlLoop(daq, [p.spec for p in prepared], TS, log=log.log, clock=tap, latching=True)
    for act in config.actuator:  # as the daemon starts: open loop idles until told a current
        loop.set_open_loop(act.name, math.nan)
        if act.setpoint is not None:
            loop.set_setpoint(act.name, act.setpoint)
    commands = Commands(loop, lambda reason, at: None, lambda: None)
    model = config.actuator[0].model or MODEL
    return Rig(loop, daq, log, log_dir, commands, config, Path(model), emulator, tap=tap)


@dataclass(frozen=True)
class Periods:
    """One actuator's log, period by period (the state and control messages zipped)."""

    state: list[dict[str, Any]]
    control: list[dict[str, Any]]
    events: list[dict[str, Any]]

    @classmethod
    def of(cls, log: Any) -> Periods:
        state, control = log.topic("/sma/w/state"), log.topic("/sma/w/control")
        assert len(state) == len(control)
        return cls(state, control, events(log))

    def first(self, ok: Callable[[int], bool], start: int = 0) -> int | None:
        """The first period from `start` where `ok(k)`, or None."""
        return next((k for k in range(start, len(self.state)) if ok(k)), None)

    def safe(self, k: int, code: str) -> bool:
        """Period `k` in the safe state for `code`: zero current, the fault in the state."""
        return self.control[k]["command_a"] == 0.0 and self.state[k]["fault"] == code
