"""Helpers shared by the subcommands: uniform errors, number arguments and progress bars."""

from __future__ import annotations

import argparse
import enum
import math
import sys
from collections.abc import Callable
from typing import Any, NoReturn


class ExitCode(enum.IntEnum):
    """What `smactl`'s exit status means (every command; listed in `smactl --help`)."""

    #: Done.
    OK = 0
    #: The command ran and did not succeed: an invalid config or input, a check that found
    #: problems, a replay that differs.
    FAILED = 1
    #: The command line cannot be run as given: an unknown option, a bad or missing value,
    #: contradicting options, a named file missing (or an output there already, without --force).
    USAGE = 2
    #: No daemon answered on the control socket: not running, another socket, no reply in time.
    UNREACHABLE = 3
    #: The daemon answered and refused: a value out of range, an unknown actuator, a clear
    #: while the fault's cause is present.
    REFUSED = 4
    #: Interrupted (Ctrl-C).
    INTERRUPTED = 130


class CommandError(Exception):
    """An error the user can fix; printed without a traceback."""


def fail(message: str, code: int = ExitCode.USAGE) -> NoReturn:
    """Prints `smactl: error: message` to stderr and exits with `code` (`ExitCode`)."""
    print(f"smactl: error: {message}", file=sys.stderr)
    raise SystemExit(int(code))


def finite_argument(
    text: str, not_parsed: str, not_finite: str, parse: Callable[[str], float] = float
) -> float:
    """`parse(text)` for an argparse `type=`: a finite float, else argparse's error with the
    command's own wording (`not_parsed` when it does not parse, `not_finite` for nan/inf)."""
    try:
        value = parse(text)
    except ValueError:
        raise argparse.ArgumentTypeError(not_parsed) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(not_finite)
    return value


def progress_bar(
    total: int, desc: str, enabled: bool = True, unit: str = "step"
) -> tuple[Callable[[int, int], None], Any]:
    """A `progress(done, total)` callback for one phase and the phase (close it): a bar on a
    terminal, else one line when it ends (`smactl.progress`)."""
    from smactl.progress import steps

    return steps(desc, total, enabled, unit)
