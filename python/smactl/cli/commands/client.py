"""The daemon's clients: `smactl set`, `traj`, `mode`, `pid`, `status`, `stop` and `clear` (SPEC
section 5; the socket protocol is docs/protocol.md).

They start in a fraction of a second: this module imports neither NumPy nor pydantic (nor
anything that does), only the socket client and the trajectory file reader; `--config` loads the
config (pydantic) only when given. `benches/cli_startup.py` measures it."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, cast

from smactl.cli.commands import add_command
from smactl.cli.commands.common import ExitCode, fail, finite_argument
from smactl.config.modes import MODES
from smactl.config.paths import default_socket_path
from smactl.loop.control.client import ControlClient
from smactl.loop.control.protocol import (
    MAX_REQUEST_BYTES,
    PID_GAINS,
    ControlError,
    RefusedError,
)
from smactl.loop.trajectory.shapes import Table, TrajectoryError, read_csv_file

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
        from smactl.config.load import load_config
        from smactl.config.problems import ConfigError

        try:
            return load_config(args.config).daemon.socket or default_socket_path()
        except ConfigError as err:
            fail(" ".join(str(err).split()))
    return default_socket_path()


def _request(args: argparse.Namespace, cmd: str, **fields: Any) -> dict[str, Any]:
    """Send one request; on refusal (exit 4) or without a daemon (exit 3) print one line."""
    try:
        with ControlClient(_socket(args), timeout=args.timeout) as client:
            return client.request(cmd, **fields)
    except RefusedError as err:
        fail(f"refused: {err.reason}", ExitCode.REFUSED)
    except ControlError as err:
        fail(str(err), ExitCode.UNREACHABLE)


def _print_queued(result: dict[str, Any], what: str) -> int:
    who = result.get("actuator")
    print(f"{what}" + (f" ({who})" if who else "") + ": queued for the next period")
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


#: Each PID gain's unit, as `smactl pid` and `status` print it.
_PID_UNITS = {"kp": " A/strain", "ti": " s", "td": " s", "n_filter": "", "tt": " s"}


def format_pid(pid: dict[str, Any]) -> str:
    """An actuator's PID gains from `status` in one line, and where they come from."""
    terms = ", ".join(f"{k} {_fmt(pid.get(k), 'g', _PID_UNITS[k])}" for k in PID_GAINS)
    changed = pid.get("changed_t")
    return terms + (" (the config's)" if changed is None else f" (set at t = {changed:.1f} s)")


def _pid(args: argparse.Namespace) -> int:
    """Sends the gains given; without any, prints the gains in force (from `status`)."""
    gains = {k: getattr(args, k) for k in PID_GAINS if getattr(args, k) is not None}
    if gains:
        result = _request(args, "pid", actuator=args.actuator, **gains)
        given = ", ".join(f"{k} {v:g}" for k, v in gains.items())
        return _print_queued(result, f"pid {given}")
    st = _request(args, "status").get("status")
    if st is None:
        fail("the daemon has not completed a period yet", ExitCode.FAILED)
    acts = st["actuators"]
    if args.actuator is not None and args.actuator not in acts:
        fail(
            f"refused: actuator: unknown actuator {args.actuator!r} (configured: "
            f"{', '.join(acts)})",
            ExitCode.REFUSED,
        )
    for name, a in acts.items():
        if args.actuator in (None, name):
            print(f"{name}: {format_pid(a['pid'])}")
    return 0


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
                fail(f"refused: {reply.get('reason')}", ExitCode.REFUSED)
            name = reply["result"]["actuator"]
            outcome = _clear_outcome(client, name, reply.get("id"))
    except ControlError as err:
        fail(str(err), ExitCode.UNREACHABLE)
    if not outcome["ok"]:
        fail(outcome["message"], ExitCode.REFUSED)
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
    fail(
        f"no decision from the daemon's loop within {CLEAR_WAIT_S:g} s (see smactl status)",
        ExitCode.UNREACHABLE,
    )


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
        pid = a.get("pid")
        if pid and (a["mode"] == "pid" or pid.get("changed_t") is not None):
            lines.append(f"    pid: {format_pid(pid)}")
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
    if args.watch is None:
        try:
            with ControlClient(_socket(args), timeout=args.timeout) as client:
                _show_status(args, client.status())
        except ControlError as err:
            fail(str(err), ExitCode.UNREACHABLE)
        return 0
    try:
        _watch(args)
    except KeyboardInterrupt:
        pass
    return 0


def _watch(args: argparse.Namespace) -> None:
    """`status --watch`: every `args.watch` seconds until Ctrl-C, riding through a daemon that
    stops or restarts (said once per outage, on stderr, then reconnected)."""
    socket_path = _socket(args)
    client: ControlClient | None = None
    down = False
    try:
        while True:
            try:
                if client is None:
                    client = ControlClient(socket_path, timeout=args.timeout).connect()
                result = client.status()
            except ControlError as err:
                if client is not None:
                    client.close()
                client = None
                if not down:  # once per outage, whatever it says meanwhile
                    print(f"smactl: {err}; retrying every {args.watch:g} s", file=sys.stderr)
                down = True
            else:
                if down:
                    print("smactl: the daemon answers again", file=sys.stderr)
                down = False
                if sys.stdout.isatty() and not args.json:
                    print("\033[H\033[J", end="")
                _show_status(args, result)
            time.sleep(args.watch)
    finally:
        if client is not None:
            client.close()


def _show_status(args: argparse.Namespace, result: dict[str, Any]) -> None:
    if args.json:
        print(json.dumps(result, allow_nan=False), flush=True)
    else:
        print(format_status(result), flush=True)


# -- registration -----------------------------------------------------------------------------


def register(sub: Any) -> None:
    """Adds set, traj, mode, pid, status, stop and clear."""
    fmt = argparse.RawDescriptionHelpFormatter

    p = add_command(
        sub,
        "set",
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

    p = add_command(
        sub,
        "traj",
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

    p = add_command(
        sub,
        "mode",
        description="Switch the controller of an actuator of the running daemon: mpc (ANPMPC), "
        "pid (the baseline; switched in bumplessly) or open-loop (the current set with "
        "`smactl set --current`; idle at zero until one is set).",
    )
    p.add_argument("mode", choices=MODES)
    _client_options(p)
    p.set_defaults(func=_mode)

    p = add_command(
        sub,
        "pid",
        formatter_class=fmt,
        description="Change the PID gains of an actuator of the running daemon, live: validated "
        "like every request (a refused gain changes nothing, exit code 4), applied at the next "
        "period, bumplessly (in pid mode the output goes on from the current applied now; in "
        "the other modes they are the gains the PID is switched in with), logged on /commands "
        "and /events, shown by `status`. Gains not given are kept. Without a gain, prints the "
        "gains in force. A config reload that rebuilds the actuator's controller takes the "
        "config's gains again.",
        epilog="Gains (the config's [actuator.pid] keys): kp in A (or the actuator's input "
        "unit) per unit strain, negative for a wire that contracts when hot; ti > 0, td >= 0, "
        "tt > 0 in seconds; n_filter > 0 (the derivative filter, tf = td / n_filter).\n"
        "Examples: smactl pid --kp -20 --ti 4; smactl pid -a wire1 --td 0; smactl pid",
    )
    for key, what in (
        ("kp", "proportional gain"),
        ("ti", "integral time, s"),
        ("td", "derivative time, s (0: a PI)"),
        ("n_filter", "derivative filter ratio"),
        ("tt", "anti-windup tracking time, s"),
    ):
        p.add_argument(f"--{key.replace('_', '-')}", dest=key, type=_number, metavar="X", help=what)
    _client_options(p)
    p.set_defaults(func=_pid)

    p = add_command(
        sub,
        "status",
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
        help="repeat every S seconds (default 1) until Ctrl-C, through daemon restarts",
    )
    p.add_argument("--json", action="store_true", help="print the raw reply as JSON")
    _client_options(p, actuator=False)
    p.set_defaults(func=_status)

    p = add_command(
        sub,
        "stop",
        description="Put one actuator (--actuator) or all of them in the safe state: zero "
        "current, reference cleared. With --exit the daemon then shuts down as on SIGTERM.",
    )
    p.add_argument("--exit", action="store_true", help="also stop the daemon")
    _client_options(p)
    p.set_defaults(func=_stop)

    p = add_command(
        sub,
        "clear",
        description="Every fault in the daemon latches: the actuator stays at zero current "
        "after the cause is gone, until a person clears it here. Refused (exit code 1) while "
        "the cause is still present. Afterwards the controller restarts from its temperature "
        "estimate, idle until `smactl set` or `smactl traj`. The reason and your uid are logged.",
    )
    p.add_argument("actuator", nargs="?", metavar="ACTUATOR", help="which actuator")
    p.add_argument("--reason", "-r", metavar="TEXT", help="why it is safe now (logged)")
    _client_options(p, actuator=False)
    p.set_defaults(func=_clear)
