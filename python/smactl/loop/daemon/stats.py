"""The loop's timing: counters over the run and a window of recent periods for the
percentiles `smactl status` shows."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Periods kept for the lateness/step-time percentiles shown by `status`.
STATS_WINDOW = 1024


@dataclass
class LoopStats:
    """Counters of the loop's timing, and a window of recent periods for percentiles."""

    periods: int = 0
    overruns: int = 0
    skipped: int = 0
    overrun_streak: int = 0
    #: Seconds the current run of overruns has lasted (its periods' work, summed).
    overrun_streak_s: float = 0.0
    lateness_max_us: float = 0.0
    step_max_us: float = 0.0
    lateness: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))
    step: np.ndarray = field(default_factory=lambda: np.zeros(STATS_WINDOW))

    def add(self, lateness_us: float, step_us: float, overrun: bool) -> None:
        """One period."""
        j = self.periods % STATS_WINDOW
        self.lateness[j] = lateness_us
        self.step[j] = step_us
        self.periods += 1
        self.lateness_max_us = max(self.lateness_max_us, lateness_us)
        self.step_max_us = max(self.step_max_us, step_us)
        if overrun:
            self.overruns += 1
            self.overrun_streak += 1
            self.overrun_streak_s += step_us * 1e-6
        else:
            self.overrun_streak = 0
            self.overrun_streak_s = 0.0

    def summary(self) -> dict[str, Any]:
        """Percentiles over the window, maxima and counters over the run."""
        n = min(self.periods, STATS_WINDOW)
        if n == 0:
            return {"periods": 0, "overruns": 0, "skipped": 0}
        late, step = self.lateness[:n], self.step[:n]
        p = np.percentile(np.stack([late, step]), [50, 99], axis=1)
        return {
            "periods": self.periods,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "lateness_us": {"p50": p[0, 0], "p99": p[1, 0], "max": self.lateness_max_us},
            "step_us": {"p50": p[0, 1], "p99": p[1, 1], "max": self.step_max_us},
            "window": n,
        }
