"""The daemon's process: start-up, the paced period loop, signals and the safe shut-down.

- **Pacing.** Period `k` is due at `t0 + k * period_s` on `time.monotonic()` (absolute
  deadlines: no drift). Each period logs `/loop` with its lateness (start - deadline), the time
  since the previous period, the work's duration and whether the work ran past the next deadline
  (an overrun). After an overrun the missed deadlines are skipped, not caught up in a burst.
  A simulated backend (`hardware = False`) is paced in real time too: the daemon calls
  `advance()` with the time to the next deadline each period; unless `unpaced` (`smactl run
  --unpaced`, refused on hardware): then periods run back to back, on a loop clock that moves
  one period per period (the reading checks judge ages on it), for scripted tests.
- **Signals.** SIGTERM/SIGINT cut the loop's sleep short (a `signal.set_wakeup_fd` pipe): a
  period runs at once in which every actuator goes idle and its current to zero through the
  normal path (so well within one period), `STOPPING=1`, then the DAQ is closed (zero
  outputs again), the socket removed and the log closed with its summary and index. SIGHUP is
  a reload (`reload`).

Each period, in order: the socket's commands (`commands`), the trajectories, the loop body
(`smactl.runner.ControlLoop.period`), the sensor channels, `/loop`, health and status
(`status`), a reload step (`reload`), then the sleep to the next deadline.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import signal
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import FrameType
from typing import Any

from smactl.config.load import load_config
from smactl.config.problems import ConfigError
from smactl.config.schema import Config
from smactl.daq.base import DaqBackend, describe
from smactl.daq.plugins import PluginError, create_backend
from smactl.loop.control import ControlError, ControlServer, RequestRecord
from smactl.loop.daemon import latches, realtime
from smactl.loop.daemon.commands import Commands
from smactl.loop.daemon.journal import Journal
from smactl.loop.daemon.live import LiveError, LiveView
from smactl.loop.daemon.prepare import (
    PreparedActuator,
    PreparedSensor,
    config_attachment,
    prepare_all,
)
from smactl.loop.daemon.reload import Reloader, one_line
from smactl.loop.daemon.stats import LoopStats
from smactl.loop.daemon.status import Health, status, status_line
from smactl.loop.notify import Notifier
from smactl.mcaplog import McapLogger, run_log_path, run_metadata
from smactl.mcaplog.private import make_dirs
from smactl.runner import FAULT_CODES, ControlLoop
from smactl.runner.latch import Latch
from smactl.runner.messages import camera_messages
from smactl.sensing.channel import SensorChannel

#: Seconds between status snapshots for `smactl status`.
STATUS_EVERY_S = 0.1
#: Seconds between routine `STATUS=` lines to systemd.
NOTIFY_STATUS_EVERY_S = 5.0
#: Consecutive failing periods (an exception out of the loop body) before the daemon gives up.
MAX_LOOP_ERRORS = 100


class DaemonError(RuntimeError):
    """The daemon cannot start; the message says why in one line."""


# -- the daemon ---------------------------------------------------------------------------------


class Daemon:
    """The `smactl run` process: `Daemon(path).run()` returns the exit code.

    `env` replaces `os.environ` for the config's defaults and for systemd's variables (tests);
    `out` receives the few human lines (start, stop, errors); `install_signals=False` leaves the
    signal handlers alone (for running it off the main thread); then call `request_stop()` and
    `request_reload()` instead.
    """

    def __init__(
        self,
        config_path: str | os.PathLike[str],
        *,
        env: Mapping[str, str] | None = None,
        out: Callable[[str], None] | None = None,
        install_signals: bool = True,
        unpaced: bool = False,
    ) -> None:
        self.path = Path(config_path)
        #: `smactl run --unpaced`: a simulated backend's periods back to back, on a clock that
        #: moves a period per period (refused on hardware).
        self.unpaced = unpaced
        self._sim_clock = math.nan
        self.env = env
        self.say = out or (lambda line: print(f"smactl: {line}", file=sys.stderr, flush=True))
        self.journal = Journal(self.say)
        self.install_signals = install_signals
        self.notify = Notifier(env)
        self.config: Config | None = None
        self.prepared: list[PreparedActuator] = []
        self.sensors: list[PreparedSensor] = []
        self.channels: dict[str, SensorChannel] = {}
        self._sensor_sample: Any = None
        self.backend: DaqBackend | None = None
        self.log: McapLogger | None = None
        self.server: ControlServer | None = None
        self.live: LiveView | None = None
        #: The real-time settings asked for, got or refused (`status`'s `realtime`).
        self.realtime: list[realtime.Outcome] = []
        self.loop: ControlLoop | None = None
        self.stats = LoopStats()
        self.t0 = 0.0
        self._stop_reason: str | None = None
        self._stop_signal_at: float | None = None
        self.commands: Commands | None = None
        self.reloader = Reloader(self)
        self.health = Health()
        self._loop_errors = 0
        #: What a stopped log does to the outputs (`[daemon] on_log_error`, resolved at start).
        self.on_log_error = "safe"
        self._log_failed = False
        self.latch_path = Path()
        self._latches_saved = 0
        self.latch_writer: latches.LatchWriter | None = None
        self._wake_r: int | None = None

    # -- the outside's handles ---------------------------------------------------------------

    def request_stop(self, reason: str = "stop requested", at: float | None = None) -> None:
        """Ask for a safe stop at the next period (what SIGTERM does); `at`: when it was asked
        (monotonic; default now)."""
        if self._stop_reason is None:
            self._stop_reason = reason
            self._stop_signal_at = time.monotonic() if at is None else at

    def request_reload(self) -> None:
        """Ask for a config reload (what SIGHUP does)."""
        self.reloader.request()

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        del frame
        if signum == signal.SIGHUP:
            self.request_reload()
        else:
            self.request_stop(f"{signal.Signals(signum).name} received")

    # -- start-up and shut-down --------------------------------------------------------------

    def run(self) -> int:
        """Start, loop until stopped, shut down safely. 0 after a clean stop; 1 if it could not
        start or had to give up."""
        previous: dict[signal.Signals, Any] = {}
        old_wakeup = -1
        wake_w = -1
        if self.install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                previous[sig] = signal.signal(sig, self._on_signal)
            # A signal also writes a byte here, so the loop's sleep ends at once on SIGTERM.
            self._wake_r, wake_w = os.pipe()
            os.set_blocking(self._wake_r, False)
            os.set_blocking(wake_w, False)
            old_wakeup = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
        old_switch = sys.getswitchinterval()
        sys.setswitchinterval(0.001)  # the helper threads hand the GIL back sooner
        code = 1
        try:
            try:
                self._start()
            except (DaemonError, ConfigError) as err:
                self.say(f"error: {one_line(str(err))}")
                self.notify.status(f"failed to start: {one_line(str(err))}")
                return 1
            code = self._run_loop()
        finally:
            self._shutdown()
            sys.setswitchinterval(old_switch)
            if self.install_signals:
                signal.set_wakeup_fd(old_wakeup)
                for fd in (self._wake_r, wake_w):
                    if fd is not None and fd >= 0:
                        os.close(fd)
                self._wake_r = None
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return code

    def _sleep_until(self, deadline: float) -> None:
        """Sleep until `deadline` (monotonic), or until a stop is requested by a signal."""
        while self._stop_reason is None:
            delay = deadline - time.monotonic()
            if delay <= 0:
                return
            if self._wake_r is None:
                time.sleep(delay)
                continue
            ready, _, _ = select.select([self._wake_r], [], [], delay)
            if ready:
                with contextlib.suppress(BlockingIOError):
                    while os.read(self._wake_r, 64):
                        pass

    def _start(self) -> None:
        self.notify.status("starting")
        config = load_config(self.path, self.env)
        if not config.actuator:
            raise DaemonError(f"{self.path}: smactl run needs at least one [[actuator]]")
        prepared, sensors = prepare_all(config)
        self.config, self.prepared, self.sensors = config, prepared, sensors
        try:
            backend = create_backend(config.daq.backend, config.daq.options)
        except PluginError as err:
            raise DaemonError(str(err)) from err
        if self.unpaced and backend.hardware:  # refused before anything is opened
            raise DaemonError(
                f"--unpaced runs a simulated backend as fast as the CPU allows; "
                f"{describe(backend)} is hardware, which runs in real time only"
            )
        self_clearing = _self_clearing(config, backend.hardware)
        restored = self._restored_latches(config)
        attachments = [config_attachment(config)] + [p.attachment() for p in prepared]
        attachments += [a for a in (s.attachment() for s in sensors) if a is not None]
        assert config.daemon.log_dir is not None
        try:
            self.log = McapLogger(
                run_log_path(config.daemon.log_dir),  # may raise OSError too (mkdir)
                run=run_metadata(
                    config.daq.backend,
                    config.daemon.experiment,
                    config=str(config.source),
                    pid=os.getpid(),
                    period_s=config.daemon.period_s,
                    actuators=",".join(config.actuator_names()),
                    sensors=",".join(config.sensor_names()) or None,
                    **{f"sensor.{s.name}.switched_on_s": repr(s.switched_on_s) for s in sensors},
                ),
                attachments=attachments,
                queue_size=config.daemon.log_queue,
                flush_s=config.daemon.log_flush_s,
                observers=[self.journal.observe],
            )
        except OSError as err:
            raise DaemonError(
                f"daemon.log_dir = {str(config.daemon.log_dir)!r}: cannot create the log: {err}"
            ) from err
        if config.daemon.live:
            try:
                self.live = LiveView(config.daemon.live_host, config.daemon.live_port)
            except LiveError as err:
                self._discard_log()
                raise DaemonError(f"daemon.live: {err}") from err
            self.log.observers.append(self.live.observe)
        # The socket before the DAQ: a second daemon must fail here, before it touches the
        # outputs the first one drives.
        self.t0 = time.monotonic()
        try:
            self.server = ControlServer(config, on_request=self._on_request).start()
        except (ControlError, OSError) as err:  # OSError: its directory cannot be made
            self._discard_log()
            raise DaemonError(f"daemon.socket = {str(config.daemon.socket)!r}: {err}") from err
        try:
            backend.open(config.actuator_names(), config.sensor_names())
        except Exception as err:  # a plugin may raise anything
            self.log.event(0.0, "critical", "daq_open_failed", f"{err}", None)
            with contextlib.suppress(Exception):
                backend.close()
            raise DaemonError(f"cannot open the DAQ ({describe(backend)}): {err}") from err
        self.backend = backend
        self.on_log_error = config.daemon.on_log_error or (
            "safe" if backend.hardware else "continue"
        )
        self.channels = {
            s.name: SensorChannel(s.name, s.calibration, s.switched_on_s) for s in sensors
        }
        self.loop = ControlLoop(
            backend,
            [p.spec for p in prepared],
            config.daemon.period_s,
            log=self.log.log,
            clock=self._loop_clock,
            latching=True,
            self_clearing=self_clearing,
        )
        self.commands = Commands(self.loop, self.request_stop, self.request_reload)
        self._restore(restored)
        for act in config.actuator:
            self.loop.set_open_loop(act.name, math.nan)  # open loop idles until told a current
            if act.setpoint is not None:
                self.loop.set_setpoint(act.name, act.setpoint)
        models = ", ".join(f"{p.spec.name}: {p.model_source}" for p in prepared)
        cals = ", ".join(f"{s.name}: {s.source or 'none'}" for s in sensors)
        self.log.event(
            0.0,
            "info",
            "started",
            f"smactl {run_metadata(config.daq.backend)['smactl_version']} on "
            f"{describe(backend)} ({'hardware' if backend.hardware else 'simulated, paced'}), "
            f"period {config.daemon.period_s} s; models: {models}"
            + (f"; calibrations: {cals}" if sensors else ""),
            None,
        )
        for p in prepared:
            for w in p.warnings:
                self.log.event(0.0, "warning", "estimate_stalled", w, p.spec.name)

    def _shutdown(self) -> None:
        """Zero every output, close the DAQ, the socket and the log (whatever was opened)."""
        if self.backend is not None and self.config is not None:
            with contextlib.suppress(Exception):
                self.backend.command(dict.fromkeys(self.config.actuator_names(), 0.0))
            with contextlib.suppress(Exception):
                self.backend.close()
            self.backend = None
        if self.server is not None:
            self.server.stop()
            self.server = None
        self._close_live()
        if self.loop is not None:
            self._save_latches()  # a change in the last period too
        if self.latch_writer is not None:
            if not self.latch_writer.close():
                self.say(f"error: the latched faults may not be saved in {self.latch_path}")
            if self.loop is not None:
                self._latch_failures()
            self.latch_writer = None
        if self.log is not None:
            t = self.loop.t_last if self.loop is not None else 0.0
            s = self.stats.summary()
            self.log.event(t, "info", "stopped", f"stopped after {s['periods']} periods", None)
            stats = self.log.close()
            late = s.get("lateness_us", {})
            self.say(
                f"stopped: {s['periods']} periods, {s['overruns']} overrun(s), lateness p99 "
                f"{late.get('p99', math.nan):.0f} us; log {stats['path']} ({stats['written']} "
                f"messages, {stats['dropped']} dropped)"
                + (f"; log error: {stats['error']}" if stats["error"] else "")
            )
            self.log = None
        self.notify.close()

    def _discard_log(self) -> None:
        """A start that failed before the DAQ was opened: no log of it is kept (nor a live
        view)."""
        self._close_live()
        assert self.log is not None
        path = self.log.path
        self.log.close()
        self.log = None
        if path is not None:
            with contextlib.suppress(OSError):
                path.unlink()

    def _close_live(self) -> None:
        if self.live is not None:
            if self.log is not None:
                self.log.observers.remove(self.live.observe)
            self.live.close()
            self.live = None

    def status_line(self) -> str:
        """The one-line status for systemd's `STATUS=` (`status.status_line`)."""
        return status_line(self)

    def _on_request(self, record: RequestRecord) -> None:
        # On the socket's thread: one deque append, and the journal's line.
        log = self.log
        if log is not None:
            log.log("/commands", record.to_log(self._loop_clock() - self.t0))
        self.journal.command(record)

    def _realtime(self) -> None:
        """The loop thread's real-time settings, each said as got or refused (`realtime`)."""
        assert self.config and self.log
        c = self.config.daemon
        self.realtime = realtime.apply(c.realtime_priority, c.lock_memory, c.cpu_affinity)
        for o in self.realtime:
            self.say(f"real time: {o.line()}")
            if not o.got:
                self.log.event(0.0, "warning", "realtime_refused", o.line(), None)

    def _loop_clock(self) -> float:
        """The loop's clock: monotonic, or unpaced the simulated one (a period per period)."""
        return self._sim_clock if self.unpaced else time.monotonic()

    # -- the loop ----------------------------------------------------------------------------

    def _run_loop(self) -> int:
        assert self.config and self.loop and self.log and self.server and self.backend
        assert self.commands
        commands = self.commands
        period = self.config.daemon.period_s
        simulated = not self.backend.hardware
        streak_limit = max(3, math.ceil(0.5 / period))
        k = 0
        self._realtime()
        t0 = self.t0 = self._sim_clock = time.monotonic()  # /commands shares the loop's start
        prev_start = math.nan
        last_status = -math.inf
        last_notify = time.monotonic()
        ready = False
        while True:
            deadline = t0 + k * period
            start = time.monotonic()
            commands.apply_all(self.server.drain(), self.config)
            stopping = self._stop_reason is not None
            if stopping:
                commands.idle_all()
                self.notify.stopping(f"stopping ({self._stop_reason}): currents to zero")
            commands.follow()
            try:
                self.loop.period()
                self._loop_errors = 0
            except Exception as err:  # a bug must not leave a current on: zero it, say why
                self._loop_errors += 1
                self._loop_error(err)
                if self._loop_errors >= MAX_LOOP_ERRORS:
                    self.say(f"error: giving up after {self._loop_errors} failing periods")
                    return 1
            if stopping:
                self._log_stopping(start)
            self._log_sensors()
            # The next deadline: skip those already missed rather than run a burst.
            k_next = k + 1
            now = time.monotonic()
            if not self.unpaced and t0 + k_next * period <= now:
                k_next = math.floor((now - t0) / period) + 1
                self.stats.skipped += k_next - k - 1
            if simulated:
                self.loop.advance((k_next - k) * period)
            end = time.monotonic()
            step_us = (end - start) * 1e6
            lateness_us = 0.0 if self.unpaced else (start - deadline) * 1e6
            overrun = not self.unpaced and end > deadline + period
            self._sim_clock += period
            self.stats.add(lateness_us, step_us, overrun)
            self.log.log(
                "/loop",
                {
                    "t": self.loop.t_last,
                    "period_us": (start - prev_start) * 1e6,
                    "lateness_us": lateness_us,
                    "overrun": overrun,
                    "step_us": step_us,
                    "log_dropped": self.log.dropped,
                    "skipped": k_next - k - 1,
                },
            )
            prev_start = start
            if stopping:
                return 0
            healthy = self.health.check(self, streak_limit)
            self._check_log()
            self._save_latches()
            if not ready:
                ready = True
                self.notify.ready(self.status_line())
                self.say(
                    f"running {len(self.config.actuator)} actuator(s) on "
                    f"{self.config.daq.backend}, period {period} s"
                    + (" (unpaced: as fast as the CPU allows)" if self.unpaced else "")
                    + (f"; live view {self.live.url}" if self.live is not None else "")
                    + "; socket "
                    f"{self.server.path}; log {self.log.path}"
                )
            if healthy and self.config.daemon.watchdog:
                self.notify.kick(end)
            if end - last_status >= STATUS_EVERY_S:
                last_status = end
                self.server.publish_status(status(self, healthy))
            if end - last_notify >= NOTIFY_STATUS_EVERY_S:
                last_notify = end
                self.notify.status(self.status_line())
            self.reloader.step()
            k = k_next
            if not self.unpaced:
                self._sleep_until(t0 + k * period)

    def _log_stopping(self, start: float) -> None:
        """The stop event, once the zero currents went out: how long after the request, and the
        wall clock then (so another process can measure it too)."""
        assert self.log and self.loop
        now = time.monotonic()
        latency = now - (self._stop_signal_at or start)
        self.log.log(
            "/events",
            {
                "t": self.loop.t_last,
                "level": "info",
                "code": "stopping",
                "message": f"{self._stop_reason}: every current commanded to zero "
                f"{latency * 1e3:.1f} ms after the request",
                "actuator": None,
                "latency_s": latency,
                "wall_time_s": time.time(),
            },
        )

    def _restored_latches(self, config: Config) -> dict[str, Latch]:
        """The latches kept from before (state file), before anything is driven."""
        assert config.daemon.state_dir is not None
        self.latch_path = latches.path_in(config.daemon.state_dir)
        try:
            make_dirs(config.daemon.state_dir)  # 0750 with its parents, as the logs'
            return latches.load(self.latch_path)
        except (OSError, latches.LatchFileError) as err:
            raise DaemonError(f"daemon.state_dir: {err}") from err

    def _restore(self, restored: Mapping[str, Latch]) -> None:
        """Holds each actuator whose fault was latched before the restart, from period one."""
        assert self.loop
        for name, la in restored.items():
            if name in self.loop.index:
                self.loop.latches[name] = la
                self.loop.event(
                    "error",
                    "latch_restored",
                    f"still latched from before: {la.code}: {la.detail}",
                    name,
                )
        self._latches_saved = self.loop.latch_changes

    def _save_latches(self) -> None:
        """The latches to the state file when they changed (rare: a fault or a clear), and the
        failures of earlier writes said."""
        assert self.loop
        self._latch_failures()
        if self.loop.latch_changes == self._latches_saved:
            return
        self._latches_saved = self.loop.latch_changes
        if self.latch_writer is None:
            self.latch_writer = latches.LatchWriter(self.latch_path)
        self.latch_writer.submit(self.loop.latches)

    def _latch_failures(self) -> None:
        """The state file's failed writes, said: the loop still holds the latches; a restart
        would not."""
        assert self.loop
        for msg in self.latch_writer.failures() if self.latch_writer else ():
            self.say(f"error: {msg}")
            self.loop.event("critical", "latch_save_failed", msg, None)

    def _check_log(self) -> None:
        """Once the log has stopped: say so where it can still be read (stderr, `STATUS=`;
        `/events` is gone) and, with `on_log_error = "safe"`, hold every actuator at zero."""
        assert self.log and self.loop
        if self.log.error is None or self._log_failed:
            return
        self._log_failed = True
        safe = self.on_log_error == "safe"
        then = "every actuator held at zero current until a restart" if safe else "control goes on"
        msg = f"the log stopped ({self.log.error}): {then}, unrecorded"
        self.say(f"error: {msg}")
        self.notify.status(msg)
        if safe:
            self.loop.hold_safe("log_failed", f"the log stopped: {self.log.error}")

    def _loop_error(self, err: Exception) -> None:
        assert self.config and self.log and self.loop
        if self._loop_errors == 1:
            self.log.event(
                self.loop.t_last,
                "critical",
                "loop_error",
                f"the control period failed: {type(err).__name__}: {err}; currents to zero",
                None,
            )
        if self.backend is not None:
            with contextlib.suppress(Exception):
                self.backend.command(dict.fromkeys(self.config.actuator_names(), 0.0))

    def _log_sensors(self) -> None:
        """Every bridge sample of this period through its channel's chain, and every camera
        frame measured (`/camera/ID/markers`, the chosen frames on `/camera/ID/image`), to the
        log."""
        assert self.loop and self.log
        sample = self.loop.last_sample
        if sample is None or sample is self._sensor_sample:
            return  # (the same sample again: a period that failed before its read)
        if not sample.sensors and not sample.cameras:
            return
        self._sensor_sample = sample
        t = self.loop.t_last
        offset = self.loop.t0 or 0.0
        for name, frames in sample.cameras.items():
            for frame in frames:
                for topic, msg in camera_messages(name, frame, t, offset):
                    self.log.log(topic, msg)
        for name, samples in sample.sensors.items():
            channel = self.channels.get(name)
            if channel is None:  # a backend reporting a channel nobody configured
                continue
            topic = f"/sensor/{name}/force"
            for b in samples:
                self.log.log(topic, channel.step(b, offset, t))


def _self_clearing(config: Config, hardware: bool) -> frozenset[str]:
    """`[daemon] self_clearing_faults`, checked: known codes, simulated backends only."""
    codes = frozenset(config.daemon.self_clearing_faults)
    unknown = sorted(codes - set(FAULT_CODES))
    if unknown:
        raise DaemonError(
            f"daemon.self_clearing_faults: unknown fault code(s) {unknown} "
            f"(known: {', '.join(FAULT_CODES)})"
        )
    if codes and hardware:
        raise DaemonError(
            f"daemon.self_clearing_faults = {sorted(codes)}: for simulated backends only; on "
            "hardware every fault latches until `smactl clear`"
        )
    return codes


def run(config_path: str | os.PathLike[str]) -> int:
    """Run the daemon in the foreground (the body of `smactl run`); the exit code."""
    return Daemon(config_path).run()
