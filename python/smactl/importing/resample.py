"""Channels sampled at their own rates brought onto the control period (pure NumPy).

A `Series` is one channel on the record's clock: strictly increasing times, values (NaN: an
invalid sample) and the longest interval between two samples that is not a gap.

- `period_average`: a command as it was applied. Each sample holds until the next one (a
  zero-order hold; the last one for the median interval), and the value of a period
  `[a, a + ts)` is that held signal's mean over the period, exactly. A period that touches an
  invalid sample or a gap, or is not wholly covered by the channel, is NaN: nothing is
  interpolated over.
- `interpolate`: a measurement at an instant: the sample itself exactly at one, else linear
  between the two samples around it; NaN when either is invalid or they are a gap apart, or
  outside the channel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Default gap: this many median sampling intervals.
GAP_FACTOR = 2.5


@dataclass(frozen=True)
class Series:
    """One channel on the record's clock (see the module doc)."""

    t: np.ndarray
    v: np.ndarray
    max_gap: float

    @property
    def step(self) -> float:
        """The median sampling interval."""
        return float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.0

    @property
    def end(self) -> float:
        """Where the last sample stops holding (its time plus the median interval)."""
        return float(self.t[-1]) + self.step

    @staticmethod
    def of(t: np.ndarray, v: np.ndarray, max_gap: float | None = None) -> Series:
        """A series with the default gap (`GAP_FACTOR` median intervals) unless given."""
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if max_gap is None:
            step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
            max_gap = GAP_FACTOR * step
        return Series(t, v, max_gap)


def _pieces(s: Series) -> tuple[np.ndarray, np.ndarray]:
    """The held pieces' ends and whether each is bad (an invalid value or longer than a gap)."""
    ends = np.append(s.t[1:], s.end)
    bad = ~np.isfinite(s.v) | ((ends - s.t) > s.max_gap)
    return ends, bad


def period_average(s: Series, starts: np.ndarray, ts: float) -> np.ndarray:
    """The held signal's mean over each `[start, start + ts)` (NaN: see the module doc)."""
    starts = np.asarray(starts, dtype=np.float64)
    if s.t.size == 0:
        return np.full(starts.shape, np.nan)
    ends, bad = _pieces(s)
    v = np.where(bad, 0.0, s.v)
    # The held signal's integral at each sample time.
    area = np.concatenate(([0.0], np.cumsum(v * (ends - s.t))))
    nbad = np.concatenate(([0], np.cumsum(bad)))

    def integral(x: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(s.t, x, side="right") - 1, 0, s.t.size - 1)
        return np.asarray(area[i] + v[i] * (np.minimum(x, ends[i]) - s.t[i]))

    stops = starts + ts
    first = np.searchsorted(s.t, starts, side="right") - 1
    last = np.searchsorted(s.t, stops, side="left") - 1
    covered = (starts >= s.t[0]) & (stops <= ends[-1]) & (first >= 0)
    fi = np.clip(first, 0, s.t.size - 1)
    li = np.clip(last, 0, s.t.size - 1)
    touched_bad = (nbad[li + 1] - nbad[fi]) > 0
    out = (integral(stops) - integral(starts)) / ts
    return np.asarray(np.where(covered & ~touched_bad, out, np.nan), dtype=np.float64)


def interpolate(s: Series, times: np.ndarray) -> np.ndarray:
    """The channel at each of `times`, linearly (NaN: see the module doc)."""
    times = np.asarray(times, dtype=np.float64)
    n = s.t.size
    if n == 0:
        return np.full(times.shape, np.nan)
    i = np.searchsorted(s.t, times, side="right") - 1
    inside = (i >= 0) & (i < n - 1)
    lo = np.clip(i, 0, max(n - 2, 0))
    hi = np.minimum(lo + 1, n - 1)
    span = s.t[hi] - s.t[lo]
    ok = inside & np.isfinite(s.v[lo]) & np.isfinite(s.v[hi]) & (span <= s.max_gap)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (times - s.t[lo]) / np.where(span > 0, span, 1.0), 0.0)
        value = s.v[lo] + w * (s.v[hi] - s.v[lo])
    out = np.where(ok, value, np.nan)
    # Exactly at a valid sample: that sample, whatever its neighbours.
    at = np.clip(i, 0, n - 1)
    exact = (i >= 0) & (times == s.t[at]) & np.isfinite(s.v[at])
    return np.asarray(np.where(exact, s.v[at], out), dtype=np.float64)
