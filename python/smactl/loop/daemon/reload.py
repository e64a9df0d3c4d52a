"""Reload: SIGHUP or a `reload` request, without stopping the loop.

The file is read and checked on a helper thread (`RELOADING=1`); a good one is applied between
two periods: only actuators whose model or controller settings changed are rebuilt, from the
current temperature estimate; the rest keep running untouched; a changed calibration file
replaces its sensor's chain. A bad one, or one that changes what needs a restart
(`prepare.restart_needed`), keeps the old config with an event and a `STATUS=` line saying why.
Either way `READY=1` follows.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from smactl import _core
from smactl.config.load import load_config
from smactl.config.problems import ConfigError, Problem
from smactl.config.schema import Config
from smactl.loop.daemon.prepare import (
    PreparedActuator,
    PreparedSensor,
    config_attachment,
    prepare_all,
    restart_needed,
)

if TYPE_CHECKING:
    from smactl.loop.daemon.process import Daemon


@dataclass
class Prepared:
    """The outcome of a reload prepared on the helper thread (`config` None: refused)."""

    config: Config | None
    prepared: list[PreparedActuator]
    error: str | None
    problems: int = 0
    sensors: list[PreparedSensor] = field(default_factory=list)


def one_line(text: str) -> str:
    """`text` with every run of white space (newlines too) as one space."""
    return " ".join(text.split())


class Reloader:
    """The daemon's reloads: asked for any time, prepared on a helper thread, applied by
    `step` between two periods. `info` is the last one's outcome for `smactl status`."""

    def __init__(self, daemon: Daemon) -> None:
        self._d = daemon
        self._wanted = False
        self._thread: threading.Thread | None = None
        self._result: Prepared | None = None
        self.info: dict[str, Any] = {"count": 0, "ok": None, "message": None}

    def request(self) -> None:
        """Ask for a reload (from a signal handler or the loop: one flag)."""
        self._wanted = True

    def step(self) -> None:
        """Between two periods: apply a finished reload, or start a wanted one."""
        if self._result is not None:
            result, self._result = self._result, None
            self._thread = None
            self._finish(result)
        if self._wanted and self._thread is None:
            self._wanted = False
            self._d.notify.reloading(f"reloading {self._d.path}")
            self._thread = threading.Thread(target=self._prepare, name="config-reload", daemon=True)
            self._thread.start()

    def _prepare(self) -> None:
        """On the helper thread: read and check the file, build nothing the loop uses."""
        d = self._d
        assert d.config
        try:
            new = load_config(d.path, d.env)
            changed = restart_needed(d.config, new)
            if changed:
                raise ConfigError(
                    [Problem("<reload>", None, f"{c}: needs a restart") for c in changed],
                    d.path,
                )
            prepared, sensors = prepare_all(new)
            result = Prepared(new, prepared, None, sensors=sensors)
        except ConfigError as err:
            result = Prepared(None, [], one_line(str(err)), len(err.problems))
        except Exception as err:  # anything else while reading: still keep the old config
            result = Prepared(None, [], f"{type(err).__name__}: {err}", 1)
        self._result = result

    def _finish(self, r: Prepared) -> None:
        d = self._d
        assert d.loop and d.log and d.server and d.config and d.commands
        loop = d.loop
        self.info["count"] += 1
        if r.config is None:
            msg = f"reload refused, old config kept: {r.error}"
            loop.event("error", "reload_failed", msg, None)
            self.info.update(ok=False, message=msg)
            d.notify.ready(f"reload refused ({r.problems} problem(s)); old config kept")
            d.say(msg)
            return
        rebuilt, failed = [], []
        for p in r.prepared:
            try:
                if loop.update(p.spec):
                    rebuilt.append(p.spec.name)
            except _core.SmactlError as err:  # checked on the helper thread: should not happen
                failed.append(f"{p.spec.name}: {err}")
        old_text = d.config.text
        d.config = r.config
        d.prepared = r.prepared
        d.server.update_config(r.config)
        t = loop.t_last
        if r.config.text != old_text:
            d.log.attach(config_attachment(r.config), t)
        for p in r.prepared:
            if p.spec.name in rebuilt:
                d.log.attach(p.attachment(), t)
        recalibrated = self._reload_sensors(r.sensors, t)
        d.commands.recheck(d.config)
        msg = f"config reloaded from {d.path}; rebuilt: {', '.join(rebuilt) or 'none'}"
        if recalibrated:
            msg += f"; new calibration: {', '.join(recalibrated)}"
        if failed:
            msg += f"; kept the old controller of {'; '.join(failed)}"
        loop.event("info", "config_reloaded", msg, None)
        self.info.update(ok=True, message=msg)
        d.notify.ready(f"reloaded; {d.status_line()}")

    def _reload_sensors(self, sensors: list[PreparedSensor], t: float) -> list[str]:
        """Swaps in the calibrations that changed (file bytes or path); returns their names."""
        d = self._d
        assert d.log
        old = {s.name: s for s in d.sensors}
        changed = []
        for s in sensors:
            before = old.get(s.name)
            if before is not None and (before.data, before.source) == (s.data, s.source):
                continue
            channel = d.channels.get(s.name)
            if channel is not None:
                channel.replace_calibration(s.calibration)
            attachment = s.attachment()
            if attachment is not None:
                d.log.attach(attachment, t)
            d.log.log(
                "/events",
                {
                    "t": t,
                    "level": "info",
                    "code": "calibration_loaded",
                    "message": f"sensor {s.name!r}: calibration {s.source or 'none'} "
                    f"(drift compensated: {channel is not None and channel.drift_compensated})",
                    "actuator": None,
                    "sensor": s.name,
                },
            )
            changed.append(s.name)
        d.sensors = list(sensors)
        return changed
