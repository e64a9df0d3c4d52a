"""Helpers shared by the subcommands: uniform errors, number arguments and progress bars."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from tqdm import tqdm


class CommandError(Exception):
    """An error the user can fix; printed without a traceback."""


def fail(message: str, code: int = 2) -> NoReturn:
    """Prints `smactl: error: message` to stderr and exits."""
    print(f"smactl: error: {message}", file=sys.stderr)
    raise SystemExit(code)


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
    """A `progress(done, total)` callback backed by a tqdm bar on stderr, and the bar (close it)."""
    bar = tqdm(
        total=total,
        desc=desc,
        unit=unit,
        disable=not enabled,
        file=sys.stderr,
        mininterval=0.5,
        leave=False,
    )

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    return update, bar


def register(sub: Any) -> None:
    """Not a command module: registers nothing."""
    del sub
