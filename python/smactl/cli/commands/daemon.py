"""The daemon itself: `smactl run` and `smactl config check` (SPEC section 5). Its clients
(`set`, `traj`, ...) are `smactl.cli.commands.client`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from smactl.cli.commands import add_command
from smactl.cli.commands.common import ExitCode, fail


def _run(args: argparse.Namespace) -> int:
    from smactl.loop.daemon import Daemon

    if not args.config.is_file():
        fail(f"config file not found: {args.config}")
    return Daemon(args.config, unpaced=args.unpaced).run()


def _config_check(args: argparse.Namespace) -> int:
    from smactl.config.problems import ConfigError
    from smactl.loop.daemon import check

    try:
        config, prepared = check(args.file)
    except ConfigError as err:
        print(str(err), file=sys.stderr)
        return ExitCode.FAILED
    names = ", ".join(f"{p.spec.name} ({p.spec.mode}, model {p.model_source})" for p in prepared)
    sensors = ", ".join(config.sensor_names()) or "none"
    print(
        f"{args.file}: ok (backend {config.daq.backend}, period {config.daemon.period_s} s, "
        f"socket {config.daemon.socket}, logs {config.daemon.log_dir}; actuators: "
        f"{names or 'none'}; sensors: {sensors})"
    )
    return 0


def _systemd_unit(args: argparse.Namespace) -> int:
    from smactl.loop.daemon.unit import render

    config = args.config.expanduser().absolute()
    if not config.is_file():
        print(f"smactl: note: {config} does not exist yet", file=sys.stderr)
    print(render(config, command=args.exec, user=args.user), end="")
    return 0


def _foxglove_layout(args: argparse.Namespace) -> int:
    names = list(args.actuator or [])
    if args.config is not None:
        from smactl.config.load import load_config
        from smactl.config.problems import ConfigError

        try:
            names += load_config(args.config).actuator_names()
        except ConfigError as err:
            fail(" ".join(str(err).split()))
    try:
        from smactl.loop.daemon.live import layout
    except ImportError:
        fail("the layout needs foxglove-sdk: pip install 'smactl[live]'")
    print(layout(names or ["wire1"]))
    return 0


# -- registration -----------------------------------------------------------------------------


def register(sub: Any) -> None:
    """Adds run, config, systemd-unit and foxglove-layout."""
    fmt = argparse.RawDescriptionHelpFormatter

    p = add_command(
        sub,
        "run",
        formatter_class=fmt,
        description="Run the real-time control daemon in the foreground (for systemd: "
        "Type=notify). It paces its loop on a monotonic clock, logs everything to one MCAP file "
        "per run and serves the control socket used by set/traj/mode/status/stop.\n\n"
        "Signals: SIGTERM or SIGINT = safe stop (every current to zero within one period, log "
        "closed with its index); SIGHUP = reload the config (a bad file keeps the old one).",
        epilog="Example: smactl run --config /etc/smactl/smactl.toml\n"
        "The shipped example (simulated wire): smactl/data/smactl.example.toml",
    )
    p.add_argument(
        "--config",
        "-c",
        type=Path,
        required=True,
        metavar="FILE",
        help="the daemon's TOML config (see `smactl config check`)",
    )
    p.add_argument(
        "--unpaced",
        action="store_true",
        help="run a simulated backend as fast as the CPU allows, periods back to back on a "
        "simulated clock (scripted tests; refused on a hardware backend)",
    )
    p.set_defaults(func=_run)

    p = add_command(
        sub,
        "config",
        description="Work with the daemon's TOML config.",
    )
    csub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    c = csub.add_parser(
        "check",
        help="validate a config file",
        description="Validate FILE as `smactl run` would: every key, the backend (its module "
        "imports, its options), each actuator's model file and controller settings. Prints every "
        "problem with its key, value and reason; exit code 0 if valid, 1 if not.",
    )
    c.add_argument("file", type=Path, metavar="FILE")
    c.set_defaults(func=_config_check)

    p = add_command(
        sub,
        "systemd-unit",
        formatter_class=fmt,
        description="Print a systemd unit that runs `smactl run` from this install (its "
        "ExecStart is this environment's smactl, so a virtual environment works), with the "
        "socket, state (latched faults) and log directories, real-time limits, and hardened "
        "to a `systemd-analyze security` exposure under 3.0 while SocketCAN, V4L2 cameras, "
        "USB serial drivers and the loopback live view still work. The install commands are "
        "in its header.",
        epilog="Example: smactl systemd-unit --config /etc/smactl/smactl.toml "
        "> /etc/systemd/system/smactl.service",
    )
    p.add_argument(
        "--config",
        "-c",
        type=Path,
        default=Path("/etc/smactl/smactl.toml"),
        metavar="FILE",
        help="the config the service runs (default /etc/smactl/smactl.toml)",
    )
    p.add_argument("--user", default="smactl", help="the service's user and group (smactl)")
    p.add_argument(
        "--exec",
        metavar="COMMAND",
        help="the command that starts smactl (default: this install's, absolute)",
    )
    p.set_defaults(func=_systemd_unit)

    p = add_command(
        sub,
        "foxglove-layout",
        formatter_class=fmt,
        description="Print a Foxglove layout (JSON; import it in Foxglove: Layouts > Import) "
        "for the daemon's live view ([daemon] live = true, then Open connection > Foxglove "
        "WebSocket, ws://127.0.0.1:8765) or a run's MCAP log: per actuator its strain against "
        "the setpoint, its current, its temperature estimate and its faults; the loop's "
        "lateness; the events. The package ships it for `wire1` (smactl/data/"
        "foxglove-layout.json).",
        epilog="Example: smactl foxglove-layout --config smactl.toml > smactl-layout.json",
    )
    p.add_argument("--config", "-c", type=Path, help="take the actuators from this config")
    p.add_argument(
        "--actuator", "-a", action="append", metavar="NAME", help="an actuator (repeatable)"
    )
    p.set_defaults(func=_foxglove_layout)
