"""The fuzzing harness: a target is a hypothesis strategy and a check; `run` feeds it `n`
generated inputs and records what came out, without stopping at the first failure.

A check runs the product on one input and returns a label for the outcome ("accepted",
"refused", ...). It catches the product's documented error itself; anything else that escapes
it (another exception type, or a `PropertyError` of the target's property: a leaked canary, a
frame accepted with a bad CRC) is a crash, kept with the first input that caused it. An input
that takes longer than `slow_s` is a crash too ("never a hang"); one that takes longer than
`hang_s` ends the process with every thread's stack (faulthandler), since it would never
return.

Hypothesis drives the generation (its strategies, with their bias to boundary values, each
example a batch of mutants: `mutate.batches`), derandomised by `seed`, with the example
database off and no shrinking: the run is a plain loop of `n` inputs, and its report is the
figures the README quotes.
"""

from __future__ import annotations

import faulthandler
import json
import os
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st

from smactl_fuzz.mutate import BATCH

T = TypeVar("T")


class PropertyError(AssertionError):
    """The product answered, but broke the target's property (the message says how)."""


Check = Callable[[Any], str]


@dataclass
class Target:
    """One fuzz target: `strategy` draws an input, `check` runs the product on it.

    `setup(workdir)` (optional) is entered once around the run and gives the check whatever it
    needs (a folder of files, a daemon); its value is passed to `make_check`.
    """

    name: str
    doc: str
    #: Lists of inputs (`mutate.batches`), from the setup's value.
    strategy: Callable[[Any], st.SearchStrategy[list[Any]]]
    make_check: Callable[[Any], Check]
    setup: Callable[[], AbstractContextManager[Any]] = nullcontext
    #: An input slower than this (s) is reported as a crash ("hang").
    slow_s: float = 2.0
    #: Filled by the setup's context after the run (e.g. the daemon's own checks).
    finish: Callable[[Any, Report], None] | None = None


@dataclass
class Crash:
    """Every input that ended the same way (exception type and where it was raised)."""

    kind: str
    message: str
    example: str
    where: str
    count: int = 1


@dataclass
class Report:
    """What a run saw: inputs, outcomes, crashes, time."""

    target: str
    seed: int
    inputs: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)
    crashes: dict[tuple[str, str], Crash] = field(default_factory=dict)
    slowest_s: float = 0.0
    seconds: float = 0.0

    @property
    def rate(self) -> float:
        """Inputs per second."""
        return self.inputs / self.seconds if self.seconds > 0 else 0.0

    def crash(self, kind: str, message: str, example: Any, err: BaseException | None) -> None:
        """Count one crash, keyed by its type and the line that raised it; keep its first
        example and traceback."""
        frames = traceback.extract_tb(err.__traceback__) if err is not None else []
        where = f"{frames[-1].filename}:{frames[-1].lineno}" if frames else "-"
        tb = traceback.format_exception(err) if err is not None else []
        key = (kind, where)
        if key in self.crashes:
            self.crashes[key].count += 1
        else:
            shown = repr(example)
            shown = shown if len(shown) <= 2000 else shown[:2000] + "..."
            self.crashes[key] = Crash(kind, message[:500], shown, "".join(tb[-8:]))

    def summary(self) -> str:
        """The run's figures, as `run.py` prints them and the README quotes them."""
        lines = [
            f"target {self.target}: {self.inputs} inputs in {self.seconds:.1f} s "
            f"({self.rate:.0f}/s), seed {self.seed}, slowest input {self.slowest_s * 1e3:.1f} ms",
            "  outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(self.outcomes.items())),
            f"  crashes: {sum(c.count for c in self.crashes.values())} "
            f"({len(self.crashes)} distinct)",
        ]
        for c in self.crashes.values():
            lines += [
                f"  - {c.kind} x{c.count}: {c.message}",
                f"    first input: {c.example}",
                "    " + c.where.replace("\n", "\n    "),
            ]
        return "\n".join(lines)


def _feed(check: Check, report: Report, x: Any, slow_s: float) -> None:
    start = time.perf_counter()
    try:
        outcome = check(x)
    except Exception as err:  # the point: record every escape, keep going
        report.crash(type(err).__name__, str(err), x, err)
        outcome = "crash"
    took = time.perf_counter() - start
    report.slowest_s = max(report.slowest_s, took)
    if took > slow_s:
        report.crash("Slow", f"one input took {took:.2f} s (limit {slow_s} s)", x, None)
    report.inputs += 1
    report.outcomes[outcome] += 1


class _Watchdog:
    """Ends the process with every thread's stack if one input runs past `hang_s` (a hang
    never returns to be recorded). One thread for the run: re-arming faulthandler's own timer
    per input cost more than the product's check."""

    def __init__(self, hang_s: float) -> None:
        self.hang_s = hang_s
        self.started = float("inf")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="fuzz-watchdog", daemon=True)

    def __enter__(self) -> _Watchdog:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()

    def _watch(self) -> None:
        while not self._stop.wait(0.5):
            if time.monotonic() - self.started > self.hang_s:
                print(f"fuzz: one input ran past {self.hang_s} s: a hang", file=sys.stderr)
                faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
                os._exit(3)


def run(
    target: Target,
    n: int,
    seed: int = 0,
    progress: Callable[[Report], None] | None = None,
    every: int = 10_000,
    hang_s: float = 60.0,
) -> Report:
    """`n` inputs of `target`, rounded up to whole batches (hypothesis may stop early if its
    strategy runs out of new examples); `progress(report)` every `every` inputs."""
    report = Report(target.name, seed)
    with target.setup() as ctx, _Watchdog(hang_s) as watchdog:
        check = target.make_check(ctx)

        @settings(
            max_examples=max(1, -(-n // BATCH)),
            database=None,
            deadline=None,
            phases=[Phase.generate],
            suppress_health_check=list(HealthCheck),
            derandomize=False,
            report_multiple_bugs=False,
        )
        @hypothesis_seed(seed)
        @given(target.strategy(ctx))
        def one(xs: list[Any]) -> None:
            for x in xs:
                watchdog.started = time.monotonic()
                try:
                    _feed(check, report, x, target.slow_s)
                finally:
                    watchdog.started = float("inf")
                if progress is not None and report.inputs % every == 0:
                    report.seconds = time.perf_counter() - start
                    progress(report)

        start = time.perf_counter()
        one()
        report.seconds = time.perf_counter() - start
        if target.finish is not None:
            start_finish = time.perf_counter()
            try:
                target.finish(ctx, report)
            except Exception as err:
                report.crash(type(err).__name__, str(err), "<after the run>", err)
            report.seconds += time.perf_counter() - start_finish
    return report


def expect(condition: bool, message: str) -> None:
    """`PropertyError(message)` unless `condition`."""
    if not condition:
        raise PropertyError(message)


def canary_free(text: str, canaries: Iterator[str] | tuple[str, ...], what: str) -> None:
    """`PropertyError` if any canary string appears in `text` (a refusal that leaks a file)."""
    for c in canaries:
        expect(c not in text, f"{what} leaks {c!r}: {text[:300]!r}")


def load_file(
    path: Path, data: bytes, load: Callable[[Path], T], error: type[Exception], canary: str
) -> T | None:
    """`data` written to `path` and loaded by `load`: what it loaded, or None where it was
    refused with `error`; a refusal of bytes that are not JSON must not quote them (the
    `canary` they carry)."""
    path.write_bytes(data)
    try:
        return load(path)
    except error as err:
        try:
            json.loads(data)
        except (ValueError, RecursionError):  # not JSON: nothing of it may come back
            canary_free(str(err).replace(str(path), "PATH"), (canary,), "refusal")
        return None
