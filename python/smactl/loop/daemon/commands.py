"""Command application: what the control socket accepted, applied to the loop between two
periods (set, traj, mode, pid, stop, reload, clear), and the trajectories being followed,
evaluated every period at `t - t_start`.

Requests were validated against the config on the socket's thread; a reload may have narrowed a
range since, so a set or traj is checked again here and dropped with an event if it no longer
fits, and after a reload every running reference is checked once more (`recheck`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from smactl import _core
from smactl.config.schema import ActuatorConfig, Config
from smactl.loop.control import commands as cmds
from smactl.loop.control.protocol import PID_GAINS
from smactl.loop.trajectory import Trajectory
from smactl.runner import ControlLoop


@dataclass
class Reference:
    """A trajectory being followed."""

    trajectory: Trajectory
    quantity: str
    t_start: float
    kind: str


def in_range(act: ActuatorConfig, traj: Trajectory, quantity: str) -> bool:
    """Whether the whole trajectory lies inside the actuator's strain or current range."""
    lo, hi = traj.bounds()
    inside = act.strain_in_range if quantity == "strain" else act.current_in_range
    return inside(lo) and inside(hi)


class Commands:
    """Applies commands to `loop` and keeps its references (trajectories being followed).

    `request_stop(reason, at)` and `request_reload()` are the daemon's: a `stop` with `exit` and
    a `reload` request end there.
    """

    def __init__(
        self,
        loop: ControlLoop,
        request_stop: Callable[[str, float], None],
        request_reload: Callable[[], None],
    ) -> None:
        self.loop = loop
        self.refs: dict[str, Reference] = {}
        #: The outcome of each actuator's last `clear` (`id`, `ok`, `message`).
        self.clears: dict[str, dict[str, Any]] = {}
        self._request_stop = request_stop
        self._request_reload = request_reload

    def idle(self, name: str) -> None:
        """Actuator `name` to its idle state: no reference, zero current."""
        self.refs.pop(name, None)
        self.loop.set_setpoint(name, math.nan)
        self.loop.set_open_loop(name, math.nan)

    def idle_all(self) -> None:
        """Every actuator idle (the stop)."""
        for name in self.loop.names:
            self.idle(name)

    def apply_all(self, commands: list[cmds.Command], config: Config) -> None:
        """The commands drained from the socket this period, in order."""
        for cmd in commands:
            self.apply(cmd, config)

    def apply(self, cmd: cmds.Command, config: Config) -> None:
        """One command, checked against `config` (the config as reloaded)."""
        loop = self.loop
        if isinstance(cmd, cmds.ReloadCommand):
            self._request_reload()
            return
        if isinstance(cmd, cmds.StopCommand):
            names = [cmd.actuator] if cmd.actuator is not None else loop.names
            for name in names:
                self.idle(name)
            loop.event(
                "info", "stopped_actuator", "idle at zero current (stop request)", cmd.actuator
            )
            if cmd.exit:
                self._request_stop("stop request", cmd.received)
            return
        if isinstance(cmd, cmds.ClearCommand):
            self._clear(cmd)
            return
        act = config.get_actuator(cmd.actuator)
        if act is None:  # cannot happen: reloads never change the actuators
            return
        if isinstance(cmd, cmds.ModeCommand):
            before = loop.mode(act.name)
            loop.set_mode(act.name, cmd.mode)
            loop.event("info", "mode_changed", f"mode {before} -> {cmd.mode}", act.name)
        elif isinstance(cmd, cmds.PidCommand):
            self._pid(cmd)
        elif isinstance(cmd, cmds.SetCommand):
            # Checked again: a reload may have narrowed the range since it was accepted.
            if cmd.strain is not None:
                what = f"set {cmd.strain:g}"
                if not self._set(act, cmd.strain, what, act.strain_in_range, loop.set_setpoint):
                    return
            elif cmd.current_a is not None:
                what, ok = f"set {cmd.current_a:g} A", act.current_in_range
                if not self._set(act, cmd.current_a, what, ok, loop.set_open_loop):
                    return
        elif isinstance(cmd, cmds.TrajCommand):
            if not in_range(act, cmd.trajectory, cmd.quantity):
                loop.event(
                    "warning", "command_dropped", "traj: outside the reloaded range", act.name
                )
                return
            kind = type(cmd.trajectory).__name__.lower()
            self.refs[act.name] = Reference(cmd.trajectory, cmd.quantity, self._t_next(), kind)
        if loop.state[act.name].fault != "none":
            loop.event(
                "warning",
                "command_while_faulted",
                f"accepted, but the actuator is in its safe state ({loop.state[act.name].fault})",
                act.name,
            )

    def _pid(self, cmd: cmds.PidCommand) -> None:
        """New PID gains from the next period on, bumplessly (`ControlLoop.set_pid_gains`); a
        `pid_gains_changed` event gives the change, the gains now in force (`gains`) and the
        period they apply from (`period`, the loop's count: `smactl replay` applies them
        there)."""
        loop, name = self.loop, cmd.actuator
        before = loop.pid[loop.index[name]]
        try:
            after = loop.set_pid_gains(name, cmd.gains)
        except _core.SmactlError as err:  # validated on the socket's thread: should not happen
            loop.event("warning", "command_dropped", f"pid: {err}", name)
            return
        change = ", ".join(f"{k} {before[k]:g} -> {after[k]:g}" for k in cmd.gains)
        loop.log(
            "/events",
            {
                "t": loop.t_last,
                "level": "info",
                "code": "pid_gains_changed",
                "message": f"pid gains {change} (bumpless, from the next period)",
                "actuator": name,
                "gains": {k: after[k] for k in PID_GAINS},
                "period": loop.periods,
            },
        )

    def _clear(self, cmd: cmds.ClearCommand) -> None:
        """A person clears a latched fault: the loop decides (refused while the cause is
        there); either way an event with the reason and the peer's uid, and the outcome in
        `clears` for `status` (the CLI waits for it there)."""
        name = cmd.actuator
        why = self.loop.clear(name)
        who = f"uid {cmd.uid}" if cmd.uid is not None else "an unknown user"
        reason = cmd.reason or "no reason given"
        if why is None:
            self.refs.pop(name, None)
            code, msg = "fault_latch_cleared", f"latched fault cleared by {who}: {reason}"
        else:
            code, msg = "clear_refused", f"clear refused ({who}: {reason}): {why}"
        self.loop.log(
            "/events",
            {
                "t": self.loop.t_last,
                "level": "info" if why is None else "warning",
                "code": code,
                "message": msg,
                "actuator": name,
                "uid": cmd.uid,
                "reason": cmd.reason,
            },
        )
        self.clears[name] = {"id": cmd.id, "ok": why is None, "message": msg}

    def _set(
        self,
        act: ActuatorConfig,
        value: float,
        what: str,
        in_range: Callable[[float], bool],
        apply: Callable[[str, float], None],
    ) -> bool:
        """Applies a `set` (`apply(name, value)`, ending a running trajectory) unless `value` is
        outside the actuator's range as reloaded: then the command is dropped, with an event."""
        if not in_range(value):
            self.loop.event(
                "warning", "command_dropped", f"{what}: outside the reloaded range", act.name
            )
            return False
        self.refs.pop(act.name, None)
        apply(act.name, value)
        return True

    def _t_next(self) -> float:
        """The loop time of the period about to run (about one period after the last one)."""
        return self.loop.t_last + (self.loop.ts if self.loop.t0 is not None else 0.0)

    def follow(self) -> None:
        """Every running trajectory's value for the period about to run, to the loop."""
        if not self.refs:
            return
        t = self._t_next()
        for name, ref in self.refs.items():
            value = ref.trajectory.value(t - ref.t_start)
            if ref.quantity == "strain":
                # The MPC gets the trajectory over its horizon ((2.37)'s yd(k+j)).
                ahead = ref.trajectory.values(self.loop.preview_times(name, t) - ref.t_start)
                self.loop.set_setpoint(name, value, ahead.tolist())
            else:
                self.loop.set_open_loop(name, value)

    def recheck(self, config: Config) -> None:
        """After a reload: a setpoint or trajectory now outside its range goes; the actuator
        idles (zero current) and an event says so."""
        for act in config.actuator:
            bad = self._outside(act)
            if bad:
                self.idle(act.name)
                self.loop.event(
                    "warning",
                    "reference_cleared",
                    f"{bad} is outside the reloaded range: idle",
                    act.name,
                )

    def _outside(self, act: ActuatorConfig) -> str:
        """What of the actuator's reference lies outside its range ("": nothing)."""
        st = self.loop.state[act.name]
        ref = self.refs.get(act.name)
        if ref is not None:
            inside = in_range(act, ref.trajectory, ref.quantity)
            return "" if inside else f"its {ref.kind} trajectory"
        if math.isfinite(st.setpoint) and not act.strain_in_range(st.setpoint):
            return f"setpoint {st.setpoint:g}"
        if math.isfinite(st.open_loop_a) and not act.current_in_range(st.open_loop_a):
            return f"open-loop current {st.open_loop_a:g} A"
        return ""
