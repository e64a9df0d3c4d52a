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


def options_argument(
    p: argparse.ArgumentParser | argparse._ArgumentGroup, flag: str = "--backend"
) -> None:
    """`--options` (alias `--backend-options`): the keyword arguments of `flag`'s backend."""
    p.add_argument(
        "--options",
        "--backend-options",
        dest="backend_options",
        metavar="JSON|TOML|FILE",
        help=f"options of {flag}'s backend: inline JSON ('{{\"seed\": 3}}') or TOML "
        "('seed = 3'), or a .json / .toml file",
    )


def read_options(text: str | None, flag: str = "--options") -> dict[str, Any]:
    """`--options`: a JSON object or TOML table, inline or in a file; errors name `flag`."""
    import json
    import tomllib
    from pathlib import Path

    if text is None:
        return {}
    path = Path(text).expanduser()
    source = text
    try:
        if path.is_file():
            source = path.read_text(encoding="utf-8")
            doc: Any = tomllib.loads(source) if path.suffix == ".toml" else json.loads(source)
        elif text.lstrip().startswith("{"):
            doc = json.loads(text)
        else:
            doc = tomllib.loads(text)
    except OSError as e:
        fail(f"{flag} {text}: cannot read: {e.strerror or e}")
    except ValueError as e:  # JSONDecodeError and TOMLDecodeError are ValueErrors
        fail(f"{flag} {text!r}: neither a JSON object nor TOML: {e}")
    if not isinstance(doc, dict):
        fail(f"{flag} {text!r}: a JSON object or TOML table of the backend's options")
    return doc
