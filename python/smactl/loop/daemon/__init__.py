"""`smactl run`: the real-time daemon (SPEC sections 5, 6 and 7).

One process, one control loop on the main thread, and helper threads that never hold it up: the
MCAP writer (`smactl.mcaplog`), the control socket (`smactl.loop.control`) and, during a reload,
the config loader. The per-period body (read the DAQ, step every controller in one Rust call
with the GIL released, command the currents, log) is `smactl.runner.ControlLoop`; this package
paces it and wires it to the rest, one module a part:

- `prepare`: from the config to controllers and sensor chains, checked before anything is
  driven; `check` is `smactl config check`; what a reload may not change.
- `preflight`: what `run` will need from the system (log directory, socket, CAN bus), checked
  for `smactl config check` without creating or driving anything.
- `process`: `Daemon`: start-up, the paced period loop, signals, the safe shut-down.
- `commands`: the socket's commands applied between two periods; trajectories followed.
- `reload`: SIGHUP / `reload`: read and checked on a helper thread, applied between periods.
- `status`: the `smactl status` snapshot, systemd's `STATUS=` line, health and the watchdog.
- `stats`: the loop's timing counters and percentiles.
- `journal`: one journal (stderr) line per accepted command and per fault, rate-limited.
- `live`: the live view, the run's topics over the Foxglove WebSocket protocol, read-only.
- `realtime`: the loop thread's SCHED_FIFO priority, locked memory and CPUs, said got or refused.
- `unit`: the systemd unit of this install (`smactl systemd-unit`), hardened.

Controller settings from the config: `[actuator.mpc]`, `[actuator.ekf]`, `[actuator.pid]` are
patches of the core's `ControllerSettings` (`smactl._core.controller_settings`), with two keys of
their own: `mpc.preset` chooses the whole controller preset (`"default"` or `"thesis"`) and
`ekf.enabled` switches the on-line adaptation (ANPM). The limits come from the actuator's table:
`u_min_a`, `u_max_a`, `temp_max_c - temp_margin_c` (the cut on the estimate, L; it is
released again below `max(L - 20, (L + ambient) / 2)`) and the period; a measured temperature is
cut at `temp_max_c` itself.

Model: `[actuator] model`, or the package's built-in model `smactl/data/default_model.json`.

Sensor channels (`[[sensor]]`): each calibration file is read and checked at start (and by
`smactl config check`), attached to the log as `calibration/NAME.json`, and its chain
(`smactl.sensing.channel.SensorChannel` over the Rust `SensorChain`) built once. Every bridge
sample of a period is stepped through it and published on `/sensor/NAME/force`. A reload
re-reads the files: a changed file replaces the chain (the thermal state follows the clock), a
bad one refuses the reload and keeps the old config, as a bad actuator model does.

Inside the package, `process` imports the others; `reload` and `status` see the `Daemon` only
as a type; `commands` and `stats` import no sibling, `prepare` only `preflight`, which imports
only `latches` (the state file it checks).
"""

from smactl.loop.daemon.prepare import (
    PreparedActuator,
    PreparedSensor,
    builtin_model_path,
    check,
    controller_settings,
    prepare,
    prepare_all,
    prepare_sensors,
    restart_needed,
)
from smactl.loop.daemon.process import (
    MAX_LOOP_ERRORS,
    NOTIFY_STATUS_EVERY_S,
    STATUS_EVERY_S,
    Daemon,
    DaemonError,
    run,
)
from smactl.loop.daemon.stats import STATS_WINDOW, LoopStats

__all__ = [
    "MAX_LOOP_ERRORS",
    "NOTIFY_STATUS_EVERY_S",
    "STATS_WINDOW",
    "STATUS_EVERY_S",
    "Daemon",
    "DaemonError",
    "LoopStats",
    "PreparedActuator",
    "PreparedSensor",
    "builtin_model_path",
    "check",
    "controller_settings",
    "prepare",
    "prepare_all",
    "prepare_sensors",
    "restart_needed",
    "run",
]
