"""`ControlLoop`: one control period for every actuator, and what it does when the DAQ fails.

It never blocks on logging: `log` must be non-blocking (see `smactl.mcaplog`).

Safety floor (SPEC section 7), per actuator: a reading refused by `checks` (missing, stale on
either clock, from a clock that went back, frozen, non-finite, outside the controller's valid
strain range) or a DAQ that failed puts the actuator at zero current in every mode (open loop
included) with a fault code saying why (`daq_error`, `sensor_missing`, `sensor_stale`,
`sensor_clock_backwards`, `sensor_clock_jump`, `sensor_frozen`, `sensor_non_finite`,
`sensor_out_of_range`); the core adds `over_temperature`, `solve_failed` and `invalid_command`.
Each change of fault is one `/events` message; a DAQ failure is one event when it starts and one
when it ends, not one per period. A failed `command()` is answered by commanding zero again, and
every actuator shows `daq_error` for the period (its output is not known); the event says
whether the zero went out. With a clock (the daemon), `read()` and `command()` are timed: longer
than half a period is a `daq_slow` event, longer than the shortest staleness limit a DAQ
failure. The heater checks add `resistance_out_of_band` (`checks`) and `no_response` (`verify`);
`hold_safe` holds every actuator (`log_failed`). With `latching` (the daemon) a fault of an
actuator once driven stays until `clear` (`latch`). An actuator without a reference (strain
setpoint nan in `mpc`/`pid`, open-loop current nan in `open-loop`) is *idle*: zero current, no
fault.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any

import numpy as np

from smactl import _core
from smactl.daq.base import ActuatorSample, DaqBackend, DaqError, Sample
from smactl.runner.checks import (
    PREVIEW_MAX,
    ActuatorSpec,
    ActuatorState,
    Freshness,
    Refusal,
    check_reading,
    limits,
)
from smactl.runner.latch import Latch
from smactl.runner.messages import CONTROL, STATE
from smactl.runner.supply import sent_duty
from smactl.runner.verify import HeatOnly, ResponseCheck, heating_direction

#: Every fault code the loop reports (the core's and its own).
FAULT_CODES = (
    "daq_error",
    "sensor_missing",
    "sensor_stale",
    "sensor_clock_backwards",
    "sensor_clock_jump",
    "sensor_frozen",
    "resistance_out_of_band",
    "no_response",
    "sensor_non_finite",
    "sensor_out_of_range",
    "sensor_invalid",
    "over_temperature",
    "solve_failed",
    "invalid_command",
    "log_failed",
)

#: A `read()` or `command()` longer than this fraction of the period is an event (`daq_slow`).
SLOW_IO_FRACTION = 0.5

#: A logging sink: `log(topic, message)`; what it returns (e.g. `McapLogger.log`'s "queued")
#: is ignored.
LogFn = Callable[[str, Mapping[str, Any]], object]


def _response_check(spec: ActuatorSpec, ts: float, t0: float = math.nan) -> ResponseCheck | None:
    """The heater check `spec` asks for (its model from temperature `t0`, default ambient), or
    None."""
    if spec.response_timeout_s is None:
        return None
    model = HeatOnly(spec.model_json, ts, t0)
    heating = heating_direction(spec.model_json)
    return ResponseCheck(spec.response_timeout_s, spec.response_min_strain, model, heating)


def _estimate(st: ActuatorState) -> float:
    """The temperature an actuator's controller last estimated (nan before its first period)."""
    return float(st.last.get("temperature_c", math.nan))


def _nolog(topic: str, msg: Mapping[str, Any]) -> None:
    del topic, msg


class ControlLoop:
    """Steps a bank of controllers against a DAQ backend, one period per `period()` call."""

    def __init__(
        self,
        daq: DaqBackend,
        actuators: Sequence[ActuatorSpec],
        ts: float,
        log: LogFn | None = None,
        stale_after_s: float | None = None,
        clock: Callable[[], float] | None = None,
        latching: bool = False,
        self_clearing: Collection[str] = (),
    ) -> None:
        if not actuators:
            raise ValueError("at least one actuator is needed")
        names = [a.name for a in actuators]
        if len(set(names)) != len(names):
            raise ValueError(f"actuator names must be unique, got {names}")
        self.daq, self.ts = daq, ts
        self.log = log or _nolog
        self.stale_after_s = stale_after_s if stale_after_s is not None else 3 * ts
        self.names = names
        self.index = {n: i for i, n in enumerate(names)}
        self.bank = _core.ControllerBank(
            [a.model_json for a in actuators],
            [a.settings_json for a in actuators],
            actuators[0].preset,
        )
        for i, a in enumerate(actuators):
            if a.preset != actuators[0].preset:
                self.bank.replace(i, a.model_json, a.settings_json, a.preset)
            self.bank.set_mode(i, a.mode)
        self.specs = list(actuators)
        self.verify = [_response_check(a, ts) for a in actuators]
        #: The current each actuator was commanded last period (what the heater check's model
        #: steps with), and what that model expects now.
        self.applied = np.zeros(len(names))
        self.expected = np.full(len(names), np.nan)
        self.limits = [limits(a, self.stale_after_s) for a in actuators]
        self.modes = [self.bank.mode(i) for i in range(len(names))]
        #: Each actuator's PID settings in force (`set_pid_gains` changes them live), and the
        #: loop time they were last changed at by a request (None: the config's).
        self.pid = [self.bank.pid_settings(i) for i in range(len(names))]
        self.pid_changed_t: list[float | None] = [None] * len(names)
        #: Periods the controllers have stepped (a change between periods names the next one).
        self.periods = 0
        self.state = {n: ActuatorState(n) for n in names}
        self.t0: float | None = None
        self.t_last = 0.0
        self.daq_errors = 0
        #: False while the DAQ fails (read, command or advance); `daq_error` says why.
        self.daq_ok = True
        self.daq_error = ""
        #: The last sample read (None if the read failed), e.g. for the sensor channels.
        self.last_sample: Sample | None = None
        self._read_ok = True
        self._write_ok = True
        #: The loop's own clock (monotonic, s) for the age of readings and the time `read()`
        #: and `command()` take; None: the backend's time (simulated runs, where wall time
        #: means nothing).
        self.clock = clock
        self.fresh = [Freshness() for _ in names]
        #: A fault every actuator is held in, whatever it reads (`hold_safe`), or None.
        self.held: tuple[str, str] | None = None
        #: Latched faults (`latching`): every fault but the `self_clearing` ones holds its
        #: actuator at zero current until `clear`; `latch_changes` counts changes (to save).
        self.latching = latching
        self.self_clearing = frozenset(self_clearing)
        self.latches: dict[str, Latch] = {}
        self.latch_changes = 0
        #: Actuators that have been driven on a good reading since they started (or were
        #: cleared): only their faults latch. An actuator never yet driven (idle, or waiting for
        #: its sensor's first reading at start) is at zero current anyway.
        self.armed: set[str] = set()
        #: What each actuator's own checks found this period, latch or not (the cause).
        self.cause: dict[str, Refusal | None] = dict.fromkeys(names)
        #: Whether the DAQ's last read / command was slow (an event marks each slow spell).
        self._slow = {"read": False, "command": False}
        #: Output ramps after a clear: loop time of the first driven period (nan: not yet).
        self.ramps: dict[str, float] = {}
        #: The temperature a cleared controller restarted from, logged with its next period.
        self._reset_c: dict[str, float] = {}

    # -- commands from the CLI, experiments or the socket -------------------------------------

    def set_setpoint(self, name: str, strain: float, preview: Sequence[float] = ()) -> None:
        """Sets an actuator's strain setpoint and, when the reference is known ahead (a
        trajectory), the setpoints of the next periods, `preview[0]` one period ahead (range
        checks are the caller's, per config). The preview is cut at its first non-finite value
        and at `PREVIEW_MAX` values (the core's limit)."""
        st = self.state[name]
        st.setpoint = float(strain)
        pv: list[float] = []
        for v in preview[:PREVIEW_MAX]:
            if not math.isfinite(v):
                break
            pv.append(float(v))
        st.preview = tuple(pv)

    def preview_times(self, name: str, t: float) -> np.ndarray:
        """The times of the setpoints a preview for the period at `t` holds: `t + ts`, `t +
        2 ts`, ... as far as the actuator's MPC looks ahead (its N2, at most `PREVIEW_MAX`)."""
        n = self.limits[self.index[name]].preview_len
        return t + self.ts * np.arange(1, n + 1)

    def set_open_loop(self, name: str, current_a: float) -> None:
        """Sets the current used in open-loop mode."""
        self.state[name].open_loop_a = float(current_a)

    def set_mode(self, name: str, mode: str) -> None:
        """Switches an actuator's mode (bumpless for the PID)."""
        i = self.index[name]
        self.bank.set_mode(i, mode)
        self.modes[i] = self.bank.mode(i)

    def mode(self, name: str) -> str:
        """An actuator's mode."""
        return self.modes[self.index[name]]

    def set_pid_gains(self, name: str, gains: Mapping[str, float]) -> dict[str, float]:
        """New PID gains for an actuator (any of `kp`, `ti`, `td`, `n_filter`, `tt`), in force
        from the next period, bumpless in `pid` mode (the core's `set_pid_gains`); returns the
        PID settings now in force. Gains the core refuses raise its error and change nothing."""
        i = self.index[name]
        self.pid[i] = self.bank.set_pid_gains(i, json.dumps(dict(gains)))
        self.pid_changed_t[i] = self.t_last
        return dict(self.pid[i])

    def idle(self, name: str) -> bool:
        """Whether the actuator has no reference in its mode (and so sits at zero current)."""
        st = self.state[name]
        ref = st.open_loop_a if self.mode(name) == "open-loop" else st.setpoint
        return not math.isfinite(ref)

    def update(self, spec: ActuatorSpec) -> bool:
        """Takes new settings for an actuator (a config reload). The controller is rebuilt only
        if its model, settings or preset changed; it then restarts from the current temperature
        estimate in the mode it was in. Returns whether it was rebuilt. Raises the core's
        error (and changes nothing) if the new controller cannot be built."""
        i = self.index[spec.name]
        old = self.specs[i]
        lim = limits(spec, self.stale_after_s)
        rebuild = (spec.model_json, spec.settings_json, spec.preset) != (
            old.model_json,
            old.settings_json,
            old.preset,
        )
        if rebuild:
            t_est = _estimate(self.state[spec.name])
            self.bank.replace(i, spec.model_json, spec.settings_json, spec.preset)
            self.bank.reset(i, t_est if math.isfinite(t_est) else None)
            self.bank.set_mode(i, self.modes[i])
            self.pid[i] = self.bank.pid_settings(i)
            self.pid_changed_t[i] = None
        self.specs[i] = spec
        self.limits[i] = lim
        kept = self.verify[i]
        check = _response_check(spec, self.ts, _estimate(self.state[spec.name]))
        if check is not None and kept is not None and not rebuild:
            check.model = kept.model  # the same model: it goes on from where it was
        self.verify[i] = check
        return rebuild

    def latch(self, name: str, code: str, detail: str) -> None:
        """Latches `code` on actuator `name`: zero current until `clear` (also used to restore
        the latches saved before a restart)."""
        self.latches[name] = Latch(code, detail, self.t_last, time.time())
        self.latch_changes += 1

    def _verify(self, i: int, strain: float, out: Mapping[str, Any]) -> Refusal:
        """The heater check of a driven period ("none" while the wire responds)."""
        check = self.verify[i]
        if check is None:
            return "none", ""
        return check.update(self.t_last, strain, float(self.expected[i])) or ("none", "")

    def _latches(self, name: str, fault: str) -> bool:
        """Whether `fault` latches on `name` now (see `armed`)."""
        return (
            self.latching
            and name in self.armed
            and fault != "none"
            and fault not in self.self_clearing
        )

    def clear(self, name: str) -> str | None:
        """Clears `name`'s latch; the reason it cannot be cleared, or None when it was. Refused
        while the cause is still there (a bad reading, a failing DAQ, an estimated temperature
        over the limit); after a clear the controller restarts from the current temperature
        estimate (model memory, EKF and PID state reset) with no reference: idle at zero
        current until it is given one."""
        latch = self.latches.get(name)
        if latch is None:
            return f"{name}: nothing latched"
        daq = None if self.daq_ok else ("daq_error", self.daq_error)
        cause = self.cause[name] or daq or self._hot(name)
        if cause is not None:
            return f"{name}: the cause is still present: {cause[0]}: {cause[1]}"
        i = self.index[name]
        t_est = _estimate(self.state[name])
        if not math.isfinite(t_est):  # never stepped: ambient, said in the log as a number
            t_est = float(json.loads(self.specs[i].model_json)["thermal"]["ambient_c"])
        self.bank.reset(i, t_est)
        self._reset_c[name] = t_est
        self.bank.set_mode(i, self.modes[i])
        self.set_setpoint(name, math.nan)
        self.set_open_loop(name, math.nan)
        if self.specs[i].clear_ramp_s > 0:
            self.ramps[name] = math.nan
        del self.latches[name]
        self.armed.discard(name)
        check = self.verify[i]
        if check is not None:
            check.reset()
        self.latch_changes += 1
        return None

    def _hot(self, name: str) -> Refusal | None:
        """An over-temperature that outlasts the latch: the estimate still over its limit."""
        t_est = _estimate(self.state[name])
        limit = self.limits[self.index[name]].temperature_limit_c
        if t_est > limit:
            return "over_temperature", f"estimated {t_est:.1f} C, limit {limit:g} C"
        return None

    def _ramp(self, i: int, driven: bool) -> float | None:
        """The command cap of actuator `i` this period (None: none): after a clear it rises
        from 0 to `u_max_a` over `clear_ramp_s`, from the first period it is driven."""
        name = self.names[i]
        start = self.ramps.get(name)
        if start is None:
            return None
        if math.isnan(start) and driven:
            start = self.ramps[name] = self.t_last
        frac = (self.t_last - start + self.ts) / self.specs[i].clear_ramp_s
        cap = 0.0 if math.isnan(start) else None if frac >= 1.0 else frac * self.limits[i].u_max_a
        self.bank.set_current_cap(i, cap)
        if cap is None:
            del self.ramps[name]
        return cap

    def hold_safe(self, code: str, detail: str) -> None:
        """Holds every actuator in its safe state (zero current, fault `code`) from the next
        period on, until the loop is rebuilt: for a failure nothing here can undo (the log
        stopped)."""
        if self.held is None:
            self.held = (code, detail)
            self.event("critical", code, f"{detail}; every actuator held at zero current", None)

    # -- the period ---------------------------------------------------------------------------

    def _daq_failed(
        self, what: str, e: Exception, outcome: str = "every actuator at zero current"
    ) -> None:
        self.daq_errors += 1
        kind = "" if isinstance(e, DaqError) else f"{type(e).__name__}: "
        self.daq_error = f"DAQ {what} failed: {kind}{e}"
        if self.daq_ok:
            self.event("error", "daq_error", f"{self.daq_error}; {outcome}", "")
        self.daq_ok = False

    def _daq_state(self) -> None:
        ok = self._read_ok and self._write_ok
        if ok and not self.daq_ok:
            self.event(
                "info",
                "daq_recovered",
                f"DAQ answering again ({self.daq_errors} failure(s) so far)",
                None,
            )
            self.daq_error = ""
        self.daq_ok = ok

    def _timed(self, what: str, call: Callable[[], Any]) -> Any:
        """`call()`, timed on the loop's clock: a slow spell is an event, and a call longer than
        the shortest staleness limit a DAQ failure (`TimeoutError`), since what it returned is
        that old by then. Exceptions are the caller's."""
        if self.clock is None:
            return call()
        start = self.clock()
        result = call()
        took = self.clock() - start
        slow = took > SLOW_IO_FRACTION * self.ts
        if slow and not self._slow[what]:
            self.event(
                "warning",
                "daq_slow",
                f"DAQ {what} took {took * 1e3:.1f} ms "
                f"(more than {SLOW_IO_FRACTION:g} of the {self.ts * 1e3:g} ms period)",
                None,
            )
        self._slow[what] = slow
        limit = min(lim.stale_after_s for lim in self.limits)
        if took > limit:
            raise TimeoutError(f"took {took:.3f} s (limit {limit:g} s)")
        return result

    def _read(self) -> Sample | None:
        # Any exception of a backend (third-party code too) is a DAQ failure, never the loop's.
        try:
            sample: Sample = self._timed("read", self.daq.read)
        except Exception as e:
            self._read_ok = False
            self._daq_failed("read", e)
            return None
        self._read_ok = True
        return sample

    def _command(self, commands: dict[str, float]) -> None:
        """Commands the currents; on a failure, zero is commanded again and the event says
        whether that went out (the outputs are unknown otherwise)."""
        try:
            self._timed("command", lambda: self.daq.command(commands))
            self._write_ok = True
            return
        except Exception as e:
            failure = e
        self._write_ok = False
        try:
            self.daq.command(dict.fromkeys(self.names, 0.0))
            outcome = "zero current commanded again"
        except Exception as e:
            outcome = (
                f"zero current could not be commanded either ({type(e).__name__}: {e}): "
                "the driver may still be driving"
            )
        self._daq_failed("command", failure, outcome)

    def advance(self, dt: float) -> None:
        """Simulated backends: moves their time by `dt`; a failure counts as a DAQ failure."""
        try:
            self.daq.advance(dt)
        except Exception as e:
            self._daq_failed("advance", e)

    def _check(self, i: int, a: ActuatorSample | None, t_now: float) -> Refusal | None:
        """Why actuator `i`'s reading cannot be used (fault code, detail), or None."""
        name = self.names[i]
        why: Refusal | None
        if not self._read_ok:
            why = "daq_error", self.daq_error
        else:
            now = self.clock() if self.clock is not None else t_now
            why = self.held or check_reading(a, t_now, now, self.fresh[i], self.limits[i])
        self.cause[name] = why
        latch = self.latches.get(name)
        return latch.refusal(name) if latch is not None else why

    def event(self, level: str, code: str, message: str, actuator: str | None) -> None:
        """Logs an event on `/events` (`actuator` None: the loop's or the DAQ's own)."""
        t = self.t_last
        self.log(
            "/events",
            {"t": t, "level": level, "code": code, "message": message, "actuator": actuator},
        )

    def period(self) -> dict[str, dict[str, Any]]:
        """Read, step, command and log once; returns each actuator's outputs."""
        sample = self._read()
        t_now = sample.t if sample else (self.t0 or 0.0) + self.t_last + self.ts
        if self.t0 is None:
            self.t0 = t_now
        self.t_last = t_now - self.t0
        self.last_sample = sample
        n = len(self.names)
        strain = np.full(n, np.nan)
        res = np.full(n, np.nan)
        latency = np.full(n, np.nan)
        valid = np.zeros(n, dtype=bool)
        readings: list[ActuatorSample | None] = [None] * n
        why: list[Refusal | None] = [None] * n
        for i, name in enumerate(self.names):
            a = sample.actuators.get(name) if sample else None
            readings[i] = a
            if a is not None:
                strain[i], res[i], latency[i] = a.strain, a.resistance_ohm, a.latency_s
            why[i] = self._check(i, a, t_now)
            valid[i] = why[i] is None
            if not valid[i]:  # a refused reading's V/I must not reach the thermal estimate
                res[i] = np.nan
        setp = np.array([self.state[nm].setpoint for nm in self.names])
        open_loop = np.array([self.state[nm].open_loop_a for nm in self.names])
        idle = [self.idle(nm) for nm in self.names]
        for i in range(n):
            if why[i] is not None and self.modes[i] == "open-loop":
                open_loop[i] = 0.0  # the core keeps open loop running on a bad reading: not here
        caps = [self._ramp(i, not idle[i] and why[i] is None) for i in range(n)]
        previews = [self.state[nm].preview for nm in self.names]
        width = max(map(len, previews), default=0)
        preview = None
        if width:
            preview = np.full((n, width), np.nan)
            for i, pv in enumerate(previews):
                preview[i, : len(pv)] = pv
        # Only a camera's readings know their latency: without one the step is as before.
        lat = latency if np.isfinite(latency).any() else None
        out = self.bank.step(strain, setp, res, valid, open_loop, preview, lat)
        self.periods += 1
        commands = {nm: float(out["command_a"][i]) for i, nm in enumerate(self.names)}
        for i, check in enumerate(self.verify):
            if check is not None:
                self.expected[i] = check.expect(float(self.applied[i]))
        sent = self._on_supply(commands, readings)
        self._command({**commands, **sent})
        # What flowed from here on: the commands (the power the model planned, on a measured
        # supply too), or zero where they failed (commanded again).
        self.applied = np.array([commands[nm] if self._write_ok else 0.0 for nm in self.names])
        self._daq_state()
        results = {}
        for i, name in enumerate(self.names):
            inputs: dict[str, Any] = {
                "valid": bool(valid[i]),
                "open_loop_a": float(open_loop[i]),
                "resistance_ohm": float(res[i]),
                "latency_s": float(latency[i]),
            }
            if previews[i]:
                inputs["setpoint_preview"] = list(previews[i])
            if caps[i] is not None:
                inputs["current_cap_a"] = caps[i]
            if (reset := self._reset_c.pop(name, None)) is not None:
                inputs["reset_c"] = reset
            if name in sent:
                inputs["command_sent"] = sent[name]
            results[name] = self._log_actuator(
                i, name, readings[i], out, setp[i], why[i], idle[i], inputs
            )
        return results

    def _on_supply(
        self, commands: Mapping[str, float], readings: list[ActuatorSample | None]
    ) -> dict[str, float]:
        """The duties corrected to a PWM driver's measured supply (`supply.sent_duty`), for
        the actuators whose reading has one."""
        out = {}
        for i, name in enumerate(self.names):
            a, lim = readings[i], self.limits[i]
            if a is None or math.isnan(lim.pwm_supply_v):
                continue
            d = sent_duty(commands[name], a.supply_v, lim.pwm_supply_v, lim.u_max_a)
            if d is not None:
                out[name] = d
        return out

    def _fault(self, i: int, out: Mapping[str, Any], why: Refusal | None, idle: bool) -> Refusal:
        """The fault code in force and its detail, refining the core's `sensor_invalid`."""
        core = out["fault"][i]
        if core == "sensor_invalid" or (core == "none" and why is not None):
            return why if why is not None else ("sensor_invalid", "reading rejected")
        if core == "invalid_command" and idle:
            return "none", ""
        if core == "over_temperature":
            return core, (
                f"estimated temperature {float(out['temperature_c'][i]):.1f} C, limit "
                f"{self.limits[i].temperature_limit_c:g} C"
            )
        if core == "solve_failed":
            return core, "the MPC could not solve"
        if core == "invalid_command":
            return core, "non-finite setpoint or current"
        return core, ""

    def _log_actuator(
        self,
        i: int,
        name: str,
        a: ActuatorSample | None,
        out: Mapping[str, Any],
        setpoint: float,
        why: Refusal | None = None,
        idle: bool = False,
        inputs: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        t = self.t_last
        st = self.state[name]
        fault, detail = self._fault(i, out, why, idle)
        if not self._write_ok:  # what the driver does now is unknown: say so per actuator
            fault, detail = "daq_error", self.daq_error
        if fault == "none" and not idle and a is not None:
            fault, detail = self._verify(i, a.strain, out)
        elif (check := self.verify[i]) is not None:
            check.reset()
        if fault == "none" and not idle:
            self.armed.add(name)
        latch = self.latches.get(name)
        if latch is None and self._latches(name, fault):
            self.latch(name, fault, detail)
            latch = self.latches[name]
        if latch is not None:
            fault, detail = latch.refusal(name)
        if fault != st.fault:
            if fault == "none":
                self.event("info", "fault_cleared", f"fault cleared (was {st.fault})", name)
            else:
                msg = f"safe state (zero current): {fault}" + (f": {detail}" if detail else "")
                self.event("error", fault, msg, name)
            st.fault = fault
        st.fault_detail = detail
        if out["model_reset"][i]:
            lost = bool(out["model_lost"][i])
            st.model_resets += 1
            st.model_reset_t = t
            st.model_reset_cause = "model_lost" if lost else "model_diverged"
            self.event(
                "warning",
                st.model_reset_cause,
                "adaptive model lost (its one-step error far above the open-loop model's): "
                "reset to the offline NPM"
                if lost
                else "adaptive model diverged: fell back to the offline NPM",
                name,
            )
        values = {"t": t, "mode": self.modes[i], **(inputs or {}), "setpoint": float(setpoint)}
        state = STATE.message(values, a, out, i)
        state["fault"] = fault
        control = CONTROL.message(values, a, out, i)
        self.log(f"/sma/{name}/state", state)
        self.log(f"/sma/{name}/control", control)
        st.last = {**state, **control}
        return st.last
