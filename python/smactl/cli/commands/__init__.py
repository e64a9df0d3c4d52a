"""Subcommands of `smactl`: one module per command family, each with `register(subparsers)`.

`COMMANDS` names every command, its module and its one-line help: `smactl --help` lists them
from here, and only the module of the command being run is imported, so a client command does not
pay for the imports of the others (the plots, the fit, SciPy). A new command is a line here and
a module (or a parser in one) that adds it with `add_command(sub, name, ...)`, which takes the
help line from here; `tests/test_cli.py` checks that the two agree.

A module sets `func=callable(args) -> int` with `set_defaults`. Errors a user can fix are
printed as one line on stderr, with an exit code of `smactl.cli.commands.common.ExitCode`
(`fail`).
"""

from __future__ import annotations

import argparse
from typing import Any

#: Every command: (its module under `smactl.cli.commands`, its one-line help), in the order
#: `smactl --help` lists them.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("daemon", "run the control daemon in the foreground"),
    "config": ("daemon", "check a daemon config file"),
    "systemd-unit": ("daemon", "print a hardened systemd unit that runs this install's daemon"),
    "foxglove-layout": ("daemon", "print a Foxglove layout for the live view or a run's log"),
    "set": ("client", "hold a strain setpoint (or an open-loop current)"),
    "traj": ("client", "follow a reference trajectory (step, sine, ramp, file)"),
    "mode": ("client", "switch an actuator's controller (mpc, pid, open-loop)"),
    "pid": ("client", "change an actuator's PID gains live, bumplessly (or show them)"),
    "status": ("client", "show the running daemon's status"),
    "stop": ("client", "put actuators in their safe state (and optionally stop the daemon)"),
    "clear": ("client", "clear an actuator's latched fault, once its cause is gone"),
    "identify": ("identify", "identify a wire: FOR curves, one network each, into a model file"),
    "fit": ("fit", "fit a model file from recordings: an identification log, or any records"),
    "import": (
        "import_data",
        "bring a bench's recordings (CSV, MAT, Parquet, MCAP) in as smactl logs",
    ),
    "export": ("export", "export logs as Parquet tables, one per topic, for DuckDB or Polars"),
    "predict": (
        "predict",
        "predict a recorded run with a model: open loop, one step, N steps, persistence",
    ),
    "replay": (
        "replay",
        "re-run a log's controller on its recorded inputs (determinism check, what-if)",
    ),
    "sim": ("sim", "run one experiment on the simulated wire, faster than real time"),
    "demo": ("sim", "identify the simulated wire, run every experiment, write the report"),
    "evaluate": (
        "sim",
        "experiments over wires x seeds x scenarios, against the PID and the floor",
    ),
    "camera": (
        "camera",
        "strain from a camera: calibrate, measure the marker, check, validate, render",
    ),
    "sensor": ("sensor", "Nitinol strain/force sensing: calibrate, report"),
}


def add_command(sub: Any, name: str, **kwargs: Any) -> argparse.ArgumentParser:
    """`sub.add_parser(name, help=..., **kwargs)` with the help line from `COMMANDS`."""
    parser: argparse.ArgumentParser = sub.add_parser(name, help=COMMANDS[name][1], **kwargs)
    return parser
