"""Progress of long work, shown the way its reader can use it: on a terminal a bar per phase
(tqdm: rate and time left), anywhere else (a pipe, a file, the journal, CI) no bar at all but
one line when each phase ends, with its size and its time.

Work reports through plain callbacks, so the computing layers need nothing from here:
`Steps = (done, total)` for one phase, `Phases = (label, done, total)` for work in several.
The command line makes them with `phases()` / `steps()`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

#: One phase's progress: `(done, total)`.
Steps = Callable[[int, int], None]
#: Progress of work in phases: `(label, done, total)`; a phase ends when `done >= total`.
Phases = Callable[[str, int, int], None]


class Phase:
    """One phase: a tqdm bar on a terminal, else a line when it is closed."""

    def __init__(
        self,
        label: str,
        total: int | None,
        unit: str = "step",
        enabled: bool = True,
        stream: TextIO | None = None,
    ) -> None:
        self.label, self.total, self.unit = label, total, unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.done = 0
        self._t0 = time.perf_counter()
        self._closed = False
        self._bar: Any = None
        if enabled and _is_terminal(self.stream):
            from tqdm import tqdm  # only for a terminal: the daemon's clients start without it

            self._bar = tqdm(
                total=total or None,
                desc=label,
                unit=unit,
                file=self.stream,
                mininterval=0.5,
                leave=False,
            )

    def update(self, done: int, total: int | None = None) -> None:
        """`done` of `total` (a total that grows, or was unknown, is taken as given)."""
        if total is not None and total != self.total:
            self.total = total
            if self._bar is not None:
                self._bar.total = total
        self.done = done
        if self._bar is not None:
            self._bar.update(done - self._bar.n)

    def advance(self, n: int) -> None:
        """`n` more done."""
        self.update(self.done + n)

    def close(self) -> None:
        """Ends the phase: the bar goes, or the line is written (once)."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            took = time.perf_counter() - self._t0
            units = self.unit if self.done == 1 or len(self.unit) < 2 else f"{self.unit}s"
            print(f"{self.label}: {self.done} {units} in {took:.1f} s", file=self.stream)

    def __enter__(self) -> Phase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def steps(label: str, total: int, enabled: bool = True, unit: str = "step") -> tuple[Steps, Phase]:
    """A `(done, total)` callback for one phase and the phase (close it)."""
    phase = Phase(label, total, unit, enabled)
    return phase.update, phase


class PhaseSet:
    """A `Phases` callback: one `Phase` per label, each closed when it is done (or by
    `close()`, for one that stopped short: a fault, an estimate of its size that was high)."""

    def __init__(
        self, enabled: bool = True, unit: str = "step", units: Mapping[str, str] | None = None
    ) -> None:
        self.enabled, self.unit, self.units = enabled, unit, dict(units or {})
        self._open: dict[str, Phase] = {}

    def __call__(self, label: str, done: int, total: int) -> None:
        phase = self._open.get(label)
        if phase is None:
            unit = self.units.get(label, self.unit)
            phase = self._open[label] = Phase(label, total, unit, self.enabled)
        phase.update(done, total)
        if done >= total:
            phase.close()

    def close(self) -> None:
        """Closes every phase still open."""
        for phase in self._open.values():
            phase.close()


def phases(
    enabled: bool = True, unit: str = "step", units: Mapping[str, str] | None = None
) -> PhaseSet:
    """A `(label, done, total)` callback (`PhaseSet`; `units` per label, else `unit`); close
    it when the work is over."""
    return PhaseSet(enabled, unit, units)


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # a closed or odd stream: no bar
        return False
