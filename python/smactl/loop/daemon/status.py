"""Status and health: the dict `smactl status` gets, the one-line `STATUS=` for systemd, and
the health that gates the watchdog.

Healthy = the loop on time (no run of overruns longer than the streak limit or than
`LATE_FOR_S` seconds), the logger alive and the DAQ answering. A fault of one actuator is not
unhealthy: that actuator is safe and the loop runs.
"""

from __future__ import annotations

import contextlib
import math
import os
from typing import TYPE_CHECKING, Any

from smactl.loop.control.protocol import PID_GAINS
from smactl.runner.latch import Latch

if TYPE_CHECKING:
    from smactl.loop.daemon.process import Daemon
    from smactl.runner import ControlLoop

#: A run of overruns whose work lasted this long (s) is unhealthy however few periods it took:
#: one `read()` blocking for 200 ms is as bad as many short overruns.
LATE_FOR_S = 0.5


class Health:
    """What is unhealthy now (empty: healthy); `check` logs and notifies each change."""

    def __init__(self) -> None:
        self.unhealthy: list[str] = []

    def check(self, d: Daemon, streak_limit: int) -> bool:
        """Whether the daemon is healthy this period; an event and a `STATUS=` line when that
        changes."""
        assert d.log and d.loop
        reasons = []
        streak = d.stats.overrun_streak
        if streak >= streak_limit or d.stats.overrun_streak_s >= LATE_FOR_S:
            late = d.stats.overrun_streak_s
            reasons.append(f"{streak} overruns in a row ({late:.2f} s late work)")
        if d.log.error is not None:
            reasons.append(f"log writer failed: {d.log.error}")
        if not d.loop.daq_ok:
            reasons.append(d.loop.daq_error or "DAQ failing")
        if reasons != self.unhealthy:
            was = self.unhealthy
            self.unhealthy = reasons
            if reasons:
                d.loop.event("error", "unhealthy", "; ".join(reasons) + " (no watchdog)", None)
                d.notify.status("unhealthy: " + "; ".join(reasons))
            elif was:
                d.loop.event("info", "healthy", "healthy again", None)
                d.notify.status(status_line(d))
        return not reasons


def _actuators(d: Daemon) -> dict[str, Any]:
    """Every actuator's mode, reference, last values and fault."""
    assert d.loop and d.commands
    loop = d.loop
    acts = {}
    for name in loop.names:
        st = loop.state[name]
        last = st.last
        ref = d.commands.refs.get(name)
        acts[name] = {
            "mode": loop.mode(name),
            "idle": loop.idle(name),
            "setpoint": st.setpoint,
            "open_loop_a": st.open_loop_a,
            "trajectory": None
            if ref is None
            else {"kind": ref.kind, "quantity": ref.quantity, "t_start": ref.t_start},
            "strain": last.get("strain", math.nan),
            "strain_pred": last.get("strain_pred", math.nan),
            "temperature_c": last.get("temperature_c", math.nan),
            "command_a": last.get("command_a", math.nan),
            "current_a": last.get("current_a", math.nan),
            "fault": st.fault,
            "fault_detail": st.fault_detail,
            "latch": _latch(loop.latches.get(name), name),
            "model_resets": {
                "count": st.model_resets,
                "last_t": st.model_reset_t if st.model_resets else None,
                "cause": st.model_reset_cause or None,
            },
            "last_clear": d.commands.clears.get(name),
            "pid": _pid(loop, name),
        }
    return acts


def _pid(loop: ControlLoop, name: str) -> dict[str, Any]:
    """The PID gains in force and when a `pid` request last changed them (`changed_t`, loop
    time; None: the config's, also after a reload rebuilt the controller)."""
    i = loop.index[name]
    return {**{k: loop.pid[i][k] for k in PID_GAINS}, "changed_t": loop.pid_changed_t[i]}


def _latch(latch: Latch | None, name: str) -> dict[str, Any] | None:
    """A latched fault as `status` shows it: what, when, and how to clear it."""
    if latch is None:
        return None
    return {**latch.to_dict(), "clear": f"smactl clear {name} --reason TEXT"}


def status(d: Daemon, healthy: bool) -> dict[str, Any]:
    """The snapshot `smactl status` shows (docs/protocol.md)."""
    assert d.loop and d.config and d.log and d.backend
    loop = d.loop
    out: dict[str, Any] = {
        "t": loop.t_last,
        "pid": os.getpid(),
        "config": str(d.path),
        "backend": d.config.daq.backend,
        "hardware": d.backend.hardware,
        "period_s": d.config.daemon.period_s,
        "healthy": healthy,
        "unhealthy": list(d.health.unhealthy),
        "actuators": _actuators(d),
        "loop": d.stats.summary(),
        "log": {**d.log.stats(), "on_error": d.on_log_error},
        "daq": {"ok": loop.daq_ok, "errors": loop.daq_errors, "error": loop.daq_error},
        "realtime": [{"setting": o.setting, "got": o.got, "detail": o.detail} for o in d.realtime],
        "reload": dict(d.reloader.info),
    }
    if d.channels:
        out["sensors"] = {
            name: {
                "calibration": next((s.source for s in d.sensors if s.name == name), None),
                "drift_compensated": ch.drift_compensated,
                "samples": ch.samples,
                "bad_samples": ch.bad_samples,
            }
            for name, ch in d.channels.items()
        }
    diagnostics = getattr(d.backend, "diagnostics", None)
    if callable(diagnostics):
        with contextlib.suppress(Exception):
            out["daq"]["diagnostics"] = diagnostics()
    return out


def status_line(d: Daemon) -> str:
    """One line for systemd's `STATUS=`: each actuator, then the loop's timing and the log."""
    assert d.loop
    parts = []
    for name in d.loop.names:
        st = d.loop.state[name]
        if st.fault != "none":
            parts.append(f"{name}: SAFE ({st.fault})")
        elif d.loop.idle(name):
            parts.append(f"{name}: idle")
        else:
            strain = st.last.get("strain", math.nan)
            ref = (
                f"{st.open_loop_a:.3f} A"
                if d.loop.mode(name) == "open-loop"
                else f"sp {st.setpoint:.4f}"
            )
            parts.append(f"{name}: {d.loop.mode(name)} {ref} strain {strain:.4f}")
    s = d.stats.summary()
    late = s.get("lateness_us", {})
    dropped = d.log.dropped if d.log else 0
    unhealthy = d.health.unhealthy
    return (
        ("unhealthy: " + "; ".join(unhealthy) + " | " if unhealthy else "")
        + "; ".join(parts)
        + f" | lateness p99 {late.get('p99', 0.0) / 1e3:.2f} ms, {s['overruns']} overrun(s), "
        f"{dropped} log msg dropped"
    )
