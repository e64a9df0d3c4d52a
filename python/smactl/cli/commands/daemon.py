"""The daemon and its clients: `smactl run`, `set`, `traj`, `mode`, `status`, `stop` and
`config check` (SPEC section 5; the socket protocol is docs/protocol.md)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, cast

from smactl.cli.commands.common import fail, finite_argument
from smactl.config.load import load_config
from smactl.config.paths import default_socket_path
from smactl.config.problems import ConfigError
from smactl.config.schema import MODES
from smactl.loop.control import MAX_REQUEST_BYTES, ControlClient, ControlError, RefusedError
from smactl.loop.trajectory import Table, TrajectoryError, read_csv_file

_EPILOG_UNITS = "Strain is a fraction (0.02 = 2 %; '2%%' is accepted too); currents in amperes."


def _fraction(text: str) -> float:
    t = text.strip()
    return float(t[:-1]) / 100.0 if t.endswith("%") else float(t)


def _strain(text: str) -> float:
    """A strain as a fraction, or a percentage with a trailing '%'."""
    return finite_argument(
        text,
        f"not a strain: {text!r} (e.g. 0.02 or 2%)",
        f"not a finite strain: {text!r}",
        _fraction,
    )


def _number(text: str) -> float:
    return finite_argument(text, f"not a number: {text!r}", f"not a finite number: {text!r}")


def _levels(text: str) -> list[float]:
    return [_strain(x) if x.strip().endswith("%") else _number(x) for x in text.split(",") if x]


def _client_options(p: argparse.ArgumentParser, actuator: bool = True) -> None:
    g = p.add_argument_group("daemon")
    g.add_argument(
        "--socket",
        type=Path,
        help=f"control socket of the daemon (default: from --config, else {default_socket_path()})",
    )
    g.add_argument(
        "--config", "-c", type=Path, help="the daemon's config file (to find its socket)"
    )
    g.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a reply")
    if actuator:
        p.add_argument(
            "--actuator",
            "-a",
            metavar="NAME",
            help="which actuator (may be left out when the daemon has only one)",
        )


def _socket(args: argparse.Namespace) -> Path:
    if args.socket is not None:
        return cast(Path, args.socket)
    if args.config is not None:
        try:
            return load_config(args.config).daemon.socket or default_socket_path()
        except ConfigError as err:
            fail(" ".join(str(err).split()))
    return default_socket_path()


def _request(args: argparse.Namespace, cmd: str, **fields: Any) -> dict[str, Any]:
    """Send one request; on refusal or without a daemon print one line and exit 2."""
    try:
        with ControlClient(_socket(args), timeout=args.timeout) as client:
            return client.request(cmd, **fields)
    except RefusedError as err:
        fail(f"refused: {err.reason}")
    except ControlError as err:
        fail(str(err))


def _print_queued(result: dict[str, Any], what: str) -> int:
    who = result.get("actuator")
    print(f"{what}" + (f" ({who})" if who else "") + ": queued for the next period")
    return 0


# -- run and config check ---------------------------------------------------------------------


def _run(args: argparse.Namespace) -> int:
    from smactl.loop.daemon import Daemon

    if not args.config.is_file():
        fail(f"config file not found: {args.config}")
    return Daemon(args.config).run()


def _config_check(args: argparse.Namespace) -> int:
    from smactl.loop.daemon import check

    try:
        config, prepared = check(args.file)
    except ConfigError as err:
        print(str(err), file=sys.stderr)
        return 1
    names = ", ".join(f"{p.spec.name} ({p.spec.mode}, model {p.model_source})" for p in prepared)
    sensors = ", ".join(config.sensor_names()) or "none"
    print(
        f"{args.file}: ok (backend {config.daq.backend}, period {config.daemon.period_s} s, "
        f"socket {config.daemon.socket}, logs {config.daemon.log_dir}; actuators: "
        f"{names or 'none'}; sensors: {sensors})"
    )
    return 0


# -- clients ----------------------------------------------------------------------------------


def _set(args: argparse.Namespace) -> int:
    if (args.strain is None) == (args.current is None):
        fail("give a STRAIN or --current A (not both)")
    result = _request(
        args, "set", actuator=args.actuator, strain=args.strain, current_a=args.current
    )
    what = f"strain {args.strain:g}" if args.strain is not None else f"current {args.current:g} A"
    return _print_queued(result, f"set {what}")


def _traj(args: argparse.Namespace) -> int:
    params: dict[str, Any] = {"kind": args.kind}
    if args.kind == "step":
        params.update(levels=args.levels, dwell_s=args.dwell, repeat=args.repeat or None)
    elif args.kind == "sine":
        params.update(
            offset=args.offset,
            amplitude=args.amplitude,
            freq_hz=args.freq,
            phase_rad=args.phase,
            duration_s=args.duration,
        )
    elif args.kind == "ramp":
        if (args.duration is None) == (args.rate is None):
            fail("ramp: give exactly one of --duration and --rate")
        params.update(start=args.start, end=args.end, duration_s=args.duration, rate=args.rate)
    else:
        path = Path(args.path).expanduser().resolve()
        try:
            table = Table.from_csv(read_csv_file(path))
        except (OSError, UnicodeDecodeError) as err:
            fail(f"cannot read {path}: {err}")
        except TrajectoryError as err:
            fail(f"{path}: {err}")
        samples = [[t, v] for t, v in zip(table.times, table.points, strict=True)]
        # Sent inline when it fits in one request (the daemon may not be able to read the
        # file); else by path, for the daemon to read.
        inline = len(json.dumps(samples)) < MAX_REQUEST_BYTES - 1024
        if inline:
            params["samples"] = samples
        else:
            params["path"] = str(path)
    params = {k: v for k, v in params.items() if v is not None}
    result = _request(args, "traj", actuator=args.actuator, quantity=args.quantity, **params)
    return _print_queued(result, f"traj {args.kind}")


def _mode(args: argparse.Namespace) -> int:
    result = _request(args, "mode", actuator=args.actuator, mode=args.mode)
    return _print_queued(result, f"mode {args.mode}")


def _stop(args: argparse.Namespace) -> int:
    result = _request(args, "stop", actuator=args.actuator, exit=args.exit or None)
    return _print_queued(result, "stop" + (" and exit" if args.exit else ""))


#: Seconds `smactl clear` waits for the loop's decision.
CLEAR_WAIT_S = 5.0


def _clear(args: argparse.Namespace) -> int:
    """Sends `clear`, then waits in `status` for the loop's decision on this request."""
    try:
        with ControlClient(_socket(args), timeout=args.timeout) as client:
            # An id no other clear has had: the decision is found in `status` by it, and a
            # connection's own counter starts at 1 every time (the last clear's decision, still
            # in `status`, would be taken for this one's).
            rid = f"clear-{os.getpid()}-{time.time_ns()}"
            reply = client.call(
                {"id": rid, "cmd": "clear", "actuator": args.actuator, "reason": args.reason or ""}
            )
            if not reply.get("ok"):
                fail(f"refused: {reply.get('reason')}")
            name = reply["result"]["actuator"]
            outcome = _clear_outcome(client, name, reply.get("id"))
    except ControlError as err:
        fail(str(err))
    if not outcome["ok"]:
        fail(outcome["message"], code=1)
    print(f"{name}: {outcome['message']}")
    return 0


def _clear_outcome(client: ControlClient, name: str, rid: Any) -> dict[str, Any]:
    """The loop's decision on `clear` request `rid` for actuator `name`, from `status`."""
    end = time.monotonic() + CLEAR_WAIT_S
    while time.monotonic() < end:
        st = client.status().get("status") or {}
        last = (st.get("actuators", {}).get(name) or {}).get("last_clear")
        if last is not None and last.get("id") == rid:
            return cast(dict[str, Any], last)
        time.sleep(0.05)
    fail(f"no decision from the daemon's loop within {CLEAR_WAIT_S:g} s (see smactl status)")


def _fmt(x: Any, spec: str = ".4f", unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:{spec}}{unit}"


def format_status(result: dict[str, Any]) -> str:
    """The human form of a `status` reply."""
    st = result.get("status")
    if st is None:
        return "the daemon has not completed a period yet"
    lines = [
        f"smactl pid {st['pid']}, {st['backend']} ({'hardware' if st['hardware'] else 'simulated'})"
        f", period {st['period_s'] * 1e3:g} ms, t = {st['t']:.1f} s, "
        + ("healthy" if st["healthy"] else "UNHEALTHY: " + "; ".join(st["unhealthy"])),
    ]
    for name, a in st["actuators"].items():
        ref = (
            "idle"
            if a["idle"]
            else (
                f"{_fmt(a['open_loop_a'], '.3f', ' A')}"
                if a["mode"] == "open-loop"
                else f"setpoint {_fmt(a['setpoint'])}"
            )
        )
        traj = f" (traj {a['trajectory']['kind']})" if a.get("trajectory") else ""
        fault = "" if a["fault"] == "none" else f"  SAFE: {a['fault']} {a['fault_detail']}"
        if a.get("latch"):
            fault += " [LATCHED]"
        lines.append(
            f"  {name}: {a['mode']:<9} {ref}{traj}  strain {_fmt(a['strain'])}  "
            f"T {_fmt(a['temperature_c'], '.1f', ' C')}  "
            f"command {_fmt(a['command_a'], '.3f', ' A')}{fault}"
        )
    loop = st["loop"]
    late = loop.get("lateness_us") or {}
    step = loop.get("step_us") or {}
    lines.append(
        f"  loop: {loop['periods']} periods, {loop['overruns']} overrun(s), {loop['skipped']} "
        f"skipped; lateness p50 {_fmt(late.get('p50'), '.0f')} p99 {_fmt(late.get('p99'), '.0f')}"
        f" max {_fmt(late.get('max'), '.0f')} us; step p50 {_fmt(step.get('p50'), '.0f')} "
        f"p99 {_fmt(step.get('p99'), '.0f')} us"
    )
    log = st["log"]
    lines.append(
        f"  log: {log['path']}: {log['written']} written, {log['dropped']} dropped, "
        f"{log['queued']} queued" + (f", ERROR {log['error']}" if log["error"] else "")
    )
    daq = st["daq"]
    if not daq["ok"] or daq["errors"]:
        lines.append(
            f"  daq: {'ok' if daq['ok'] else 'FAILING'}, {daq['errors']} error(s) {daq['error']}"
        )
    rl = st["reload"]
    if rl.get("count"):
        lines.append(f"  last reload: {rl['message']}")
    return "\n".join(lines)


def _status(args: argparse.Namespace) -> int:
    try:
        client = ControlClient(_socket(args), timeout=args.timeout).connect()
    except ControlError as err:
        fail(str(err))
    try:
        while True:
            try:
                result = client.status()
            except ControlError as err:
                fail(str(err))
            if args.json:
                print(json.dumps(result, allow_nan=False), flush=True)
            else:
                if args.watch is not None and sys.stdout.isatty():
                    print("\033[H\033[J", end="")
                print(format_status(result), flush=True)
            if args.watch is None:
                return 0
            time.sleep(args.watch)
    except KeyboardInterrupt:
        return 0
    finally:
        client.close()


# -- registration -----------------------------------------------------------------------------


def register(sub: Any) -> None:
    """Adds run, config, set, traj, mode, status and stop."""
    fmt = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser(
        "run",
        help="run the control daemon in the foreground",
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
    p.set_defaults(func=_run)

    p = sub.add_parser(
        "config",
        help="check a daemon config file",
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

    p = sub.add_parser(
        "set",
        help="hold a strain setpoint (or an open-loop current)",
        formatter_class=fmt,
        description="Hold a strain setpoint on an actuator of the running daemon (used in mpc "
        "and pid modes), or with --current the current used in open-loop mode. Cancels a running "
        "trajectory. A value outside the configured range is refused and changes nothing.",
        epilog=_EPILOG_UNITS + "\nExamples: smactl set 0.02; smactl set 2% -a wire1; "
        "smactl set --current 0.3",
    )
    p.add_argument(
        "strain",
        type=_strain,
        nargs="?",
        metavar="STRAIN",
        help="strain setpoint (fraction, or a percentage like 2%%)",
    )
    p.add_argument(
        "--current",
        type=_number,
        metavar="U",
        help="open-loop command instead, in the actuator's input unit (A for a current input; "
        "V, a PWM duty or W for the others)",
    )
    _client_options(p)
    p.set_defaults(func=_set)

    p = sub.add_parser(
        "traj",
        help="follow a reference trajectory (step, sine, ramp, file)",
        formatter_class=fmt,
        description="Make an actuator follow a trajectory from the next period on. The whole "
        "range of the trajectory must be inside the configured range, else it is refused.",
        epilog=_EPILOG_UNITS + "\nExamples:\n"
        "  smactl traj step --levels 0.01,0.03,0.02 --dwell 10\n"
        "  smactl traj sine --offset 0.02 --amplitude 0.01 --freq 0.05\n"
        "  smactl traj ramp --start 0 --end 0.03 --duration 20\n"
        "  smactl traj file reference.csv        (CSV t,value; # comments)",
    )
    tsub = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--quantity",
        choices=("strain", "current"),
        default="strain",
        help="what the values are: strain setpoints (default) or open-loop currents (A)",
    )
    _client_options(common)
    t = tsub.add_parser(
        "step",
        parents=[common],
        help="levels held in turn",
        description="Levels held DWELL seconds each; the last one after (or "
        "cycling with --repeat).",
    )
    t.add_argument(
        "--levels", type=_levels, required=True, metavar="L1,L2,...", help="comma-separated levels"
    )
    t.add_argument("--dwell", type=_number, required=True, metavar="S", help="seconds per level")
    t.add_argument("--repeat", action="store_true", help="cycle through the levels")
    t = tsub.add_parser(
        "sine",
        parents=[common],
        help="a sine around an offset",
        description="offset + amplitude sin(2 pi freq t + phase); held after --duration if given.",
    )
    t.add_argument("--offset", type=_strain, required=True)
    t.add_argument("--amplitude", type=_strain, required=True)
    t.add_argument("--freq", type=_number, required=True, metavar="HZ")
    t.add_argument("--phase", type=_number, default=None, metavar="RAD")
    t.add_argument("--duration", type=_number, default=None, metavar="S")
    t = tsub.add_parser(
        "ramp",
        parents=[common],
        help="a linear ramp",
        description="Linear from --start to --end over --duration seconds or at "
        "--rate units per second; then --end.",
    )
    t.add_argument("--start", type=_strain, required=True)
    t.add_argument("--end", type=_strain, required=True)
    t.add_argument("--duration", type=_number, default=None, metavar="S")
    t.add_argument("--rate", type=_number, default=None, metavar="PER_S")
    t = tsub.add_parser(
        "file",
        parents=[common],
        help="a table from a CSV file",
        description="Linear interpolation through a CSV of t,value rows (comma, "
        "semicolon, tab or space separated, # comments, an optional header). "
        "Read here and sent inline when it fits in one request, else sent as an "
        "absolute path for the daemon to read.",
    )
    t.add_argument("path", metavar="CSV")
    p.set_defaults(func=_traj)
    for action in tsub.choices.values():
        action.set_defaults(func=_traj)

    p = sub.add_parser(
        "mode",
        help="switch an actuator's controller (mpc, pid, open-loop)",
        description="Switch the controller of an actuator of the running daemon: mpc (ANPMPC), "
        "pid (the baseline; switched in bumplessly) or open-loop (the current set with "
        "`smactl set --current`; idle at zero until one is set).",
    )
    p.add_argument("mode", choices=MODES)
    _client_options(p)
    p.set_defaults(func=_mode)

    p = sub.add_parser(
        "status",
        help="show the running daemon's status",
        description="Show the running daemon's status: per actuator its mode, reference, "
        "strain, estimated temperature, current and fault; the loop's timing; the log.",
    )
    p.add_argument(
        "--watch",
        "-w",
        type=float,
        nargs="?",
        const=1.0,
        default=None,
        metavar="S",
        help="repeat every S seconds (default 1) until Ctrl-C",
    )
    p.add_argument("--json", action="store_true", help="print the raw reply as JSON")
    _client_options(p, actuator=False)
    p.set_defaults(func=_status)

    p = sub.add_parser(
        "stop",
        help="put actuators in their safe state (and optionally stop the daemon)",
        description="Put one actuator (--actuator) or all of them in the safe state: zero "
        "current, reference cleared. With --exit the daemon then shuts down as on SIGTERM.",
    )
    p.add_argument("--exit", action="store_true", help="also stop the daemon")
    _client_options(p)
    p.set_defaults(func=_stop)

    p = sub.add_parser(
        "clear",
        help="clear an actuator's latched fault, once its cause is gone",
        description="Every fault in the daemon latches: the actuator stays at zero current "
        "after the cause is gone, until a person clears it here. Refused (exit code 1) while "
        "the cause is still present. Afterwards the controller restarts from its temperature "
        "estimate, idle until `smactl set` or `smactl traj`. The reason and your uid are logged.",
    )
    p.add_argument("actuator", nargs="?", metavar="ACTUATOR", help="which actuator")
    p.add_argument("--reason", "-r", metavar="TEXT", help="why it is safe now (logged)")
    _client_options(p, actuator=False)
    p.set_defaults(func=_clear)
