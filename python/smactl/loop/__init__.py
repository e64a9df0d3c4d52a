"""The loop layer: the real-time daemon and what talks to it while it runs.

- `daemon/`: `smactl run`, one module a part: `process` (start-up, pacing, signals, shut-down),
  `commands` (command application), `reload`, `status` (and health), `prepare` (config to
  controllers), `stats` (timing).
- `control/`: the control socket (SPEC section 7): `protocol` (wire format), `commands`,
  `requests` (schema and config checks), `transport` (socket file, connections), `server`,
  `client` (`smactl.control` is the client's documented name).
- `trajectory`: setpoint trajectories (tables, expressions) a `traj` request carries.
- `notify`: systemd's `sd_notify` (READY, STATUS, WATCHDOG, ...).

The per-period body itself is `smactl.runner.ControlLoop` (shared with the experiments).

May import: `smactl._core`, `smactl.config`, `smactl.daq`, `smactl.model`, `smactl.sensing`
(calibrated channels), the logs (`smactl.mcaplog`) and `smactl.runner`; not the experiments or
the CLI.
"""
