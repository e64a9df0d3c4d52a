"""The trajectories themselves: step, sine, ramp and table (a file's), each a pure function of
the time since it started, and the CSV reader of `traj file`. Plain Python (NumPy only inside
the vectorised `values`), so the `smactl traj` client reads a file without importing it."""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the vectorised forms import NumPy when called
    import numpy as np

#: Largest table a `file` trajectory may hold, and the largest CSV read.
MAX_SAMPLES = 100_000
MAX_FILE_BYTES = 4 << 20
MAX_LEVELS = 10_000
#: Shortest step dwell (s): far below any control period, and `tau / dwell_s` stays a sane
#: number of steps (1e-300 made it overflow an int64).
MIN_DWELL_S = 1e-3


class TrajectoryError(ValueError):
    """A trajectory request that cannot be turned into a trajectory; the message names the key."""


def _tau(tau: float) -> float:
    return tau if tau > 0.0 else 0.0  # also maps nan to 0 (nan > 0 is False)


def _taus(taus: np.ndarray) -> np.ndarray:
    import numpy as np

    t = np.asarray(taus, dtype=float)
    return np.where(t > 0.0, t, 0.0)


@dataclass(frozen=True, slots=True)
class Step:
    """Levels held `dwell_s` each, in order; then the last level (or again from the first if
    `repeat`)."""

    levels: tuple[float, ...]
    dwell_s: float
    repeat: bool = False

    def __post_init__(self) -> None:
        if not self.levels:
            raise TrajectoryError("levels: at least one level is needed")
        if not all(math.isfinite(x) for x in self.levels):
            raise TrajectoryError("levels: must be finite numbers")
        if not (math.isfinite(self.dwell_s) and self.dwell_s >= MIN_DWELL_S):
            raise TrajectoryError(
                f"dwell_s = {self.dwell_s!r}: must be a number of at least {MIN_DWELL_S} s"
            )

    @property
    def duration_s(self) -> float:
        """When the trajectory reaches its final value (inf if it repeats)."""
        return math.inf if self.repeat else len(self.levels) * self.dwell_s

    def value(self, tau: float) -> float:
        """The level in force at `tau`."""
        n = len(self.levels)
        x = _tau(tau) / self.dwell_s
        if not math.isfinite(x):  # tau = inf: the final level (the first, for an endless one)
            return self.levels[0 if self.repeat else n - 1]
        k = math.floor(x)
        return self.levels[k % n if self.repeat else min(k, n - 1)]

    def values(self, taus: np.ndarray) -> np.ndarray:
        """`value` at every element of `taus`."""
        import numpy as np

        t = _taus(taus)
        n = len(self.levels)
        with np.errstate(invalid="ignore"):
            k = np.floor(t / self.dwell_s)
        k = np.where(np.isfinite(k), k, 0 if self.repeat else n - 1)
        # Wrapped or clipped while still floats: the cast then always fits an int64.
        k = np.mod(k, n) if self.repeat else np.minimum(k, n - 1)
        out: np.ndarray = np.asarray(self.levels, dtype=float)[k.astype(np.int64)]
        return out

    def bounds(self) -> tuple[float, float]:
        """(lowest, highest) value."""
        return min(self.levels), max(self.levels)


@dataclass(frozen=True, slots=True)
class Sine:
    """`offset + amplitude sin(2 pi freq_hz tau + phase_rad)`; held after `duration_s`."""

    offset: float
    amplitude: float
    freq_hz: float
    phase_rad: float = 0.0
    duration_s: float = math.inf

    def __post_init__(self) -> None:
        for key in ("offset", "amplitude", "phase_rad"):
            if not math.isfinite(getattr(self, key)):
                raise TrajectoryError(f"{key} = {getattr(self, key)!r}: must be finite")
        if not (math.isfinite(self.freq_hz) and self.freq_hz > 0):
            raise TrajectoryError(f"freq_hz = {self.freq_hz!r}: must be a positive number")
        if not self.duration_s > 0:
            raise TrajectoryError(f"duration_s = {self.duration_s!r}: must be positive")

    def value(self, tau: float) -> float:
        """The reference at `tau`."""
        t = min(_tau(tau), self.duration_s)
        if math.isinf(t):
            t = 0.0  # an endless sine has no final value: give the initial one
        return self.offset + self.amplitude * math.sin(
            2 * math.pi * self.freq_hz * t + self.phase_rad
        )

    def values(self, taus: np.ndarray) -> np.ndarray:
        """`value` at every element of `taus`."""
        import numpy as np

        t = np.minimum(_taus(taus), self.duration_s)
        t = np.where(np.isinf(t), 0.0, t)
        return self.offset + self.amplitude * np.sin(2 * np.pi * self.freq_hz * t + self.phase_rad)

    def bounds(self) -> tuple[float, float]:
        """offset -/+ |amplitude| (all of it is reached once the sine runs a full period)."""
        a = abs(self.amplitude)
        return self.offset - a, self.offset + a


@dataclass(frozen=True, slots=True)
class Ramp:
    """From `start` to `end` linearly over `duration_s`, then `end`."""

    start: float
    end: float
    duration_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start) and math.isfinite(self.end)):
            raise TrajectoryError("start, end: must be finite numbers")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise TrajectoryError(f"duration_s = {self.duration_s!r}: must be a positive number")

    @classmethod
    def with_rate(cls, start: float, end: float, rate: float) -> Ramp:
        """The ramp from `start` to `end` at `rate` units per second (sign ignored)."""
        if not (math.isfinite(rate) and rate != 0):
            raise TrajectoryError(f"rate = {rate!r}: must be a non-zero number")
        return cls(start, end, max(abs(end - start) / abs(rate), 1e-9))

    def value(self, tau: float) -> float:
        """The reference at `tau`."""
        x = _tau(tau) / self.duration_s
        if x >= 1.0:
            return self.end
        return self.start + (self.end - self.start) * x

    def values(self, taus: np.ndarray) -> np.ndarray:
        """`value` at every element of `taus`."""
        import numpy as np

        x = _taus(taus) / self.duration_s
        return np.where(
            x >= 1.0, self.end, self.start + (self.end - self.start) * np.minimum(x, 1.0)
        )

    def bounds(self) -> tuple[float, float]:
        """(lowest, highest) value."""
        return min(self.start, self.end), max(self.start, self.end)


@dataclass(frozen=True, slots=True)
class Table:
    """Linear interpolation through (`times`, `values`); the first value before, the last
    after. `times` strictly increasing, from 0 or later."""

    times: tuple[float, ...]
    points: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.times or len(self.times) != len(self.points):
            raise TrajectoryError("samples: need at least one (t, value) pair")
        if len(self.times) > MAX_SAMPLES:
            raise TrajectoryError(f"samples: at most {MAX_SAMPLES}, got {len(self.times)}")
        if not all(math.isfinite(x) for x in (*self.times, *self.points)):
            raise TrajectoryError("samples: every t and value must be a finite number")
        # The messages give the row, not the values: the table may come from a file the
        # client could not read itself (see `read_csv_file`).
        if self.times[0] < 0:
            raise TrajectoryError("samples: times start at 0 or later (row 0 is negative)")
        for i in range(1, len(self.times)):
            if not self.times[i] > self.times[i - 1]:
                raise TrajectoryError(f"samples: times must increase strictly (row {i})")

    @property
    def duration_s(self) -> float:
        """The last sample's time."""
        return self.times[-1]

    def value(self, tau: float) -> float:
        """The interpolated reference at `tau`."""
        t = _tau(tau)
        ts, vs = self.times, self.points
        if t <= ts[0]:
            return vs[0]
        if t >= ts[-1]:
            return vs[-1]
        lo, hi = 0, len(ts) - 1
        while hi - lo > 1:  # binary search: ts[lo] <= t < ts[hi]
            mid = (lo + hi) // 2
            if ts[mid] <= t:
                lo = mid
            else:
                hi = mid
        w = (t - ts[lo]) / (ts[hi] - ts[lo])
        return vs[lo] + (vs[hi] - vs[lo]) * w

    def values(self, taus: np.ndarray) -> np.ndarray:
        """`value` at every element of `taus`."""
        import numpy as np

        out: np.ndarray = np.interp(_taus(taus), np.asarray(self.times), np.asarray(self.points))
        return out

    def bounds(self) -> tuple[float, float]:
        """(lowest, highest) sample: interpolation never leaves it."""
        return min(self.points), max(self.points)

    @classmethod
    def from_csv(cls, text: str) -> Table:
        """Parse `t,value` rows (comma, semicolon, tab or space separated; `#` comments; an
        optional non-numeric header line)."""
        times: list[float] = []
        points: list[float] = []
        for lineno, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            cells = line.replace(";", ",").replace("\t", ",").replace(" ", ",").split(",")
            cells = [c for c in cells if c]
            try:
                if len(cells) != 2:
                    raise ValueError(f"expected 2 columns, got {len(cells)}")
                t, v = float(cells[0]), float(cells[1])
            except ValueError as err:
                if not times and _is_header(cells):
                    continue  # a header line before the data
                # Not float()'s message: it quotes the cell, and the daemon may read files its
                # client cannot (a refusal must not leak them).
                why = str(err) if len(cells) != 2 else "not a number"
                raise TrajectoryError(f"line {lineno}: {why}") from None
            times.append(t)
            points.append(v)
            if len(times) > MAX_SAMPLES:
                raise TrajectoryError(f"samples: at most {MAX_SAMPLES}")
        return cls(tuple(times), tuple(points))


def _is_header(cells: Sequence[str]) -> bool:
    def number(c: str) -> bool:
        try:
            float(c)
        except ValueError:
            return False
        return True

    return not any(number(c) for c in cells)


Trajectory = Step | Sine | Ramp | Table


def read_csv_file(path: str | os.PathLike[str]) -> str:
    """The text of the regular file at `path` (UTF-8, at most MAX_FILE_BYTES). `OSError`,
    `UnicodeDecodeError` or `TrajectoryError` (not a regular file, too large) say why not.

    Never blocks and never reads without bound: the path is checked before it is opened (so a
    device is not even opened), opened non-blocking (a FIFO swapped in meanwhile cannot hang
    the reader), checked again on the opened file (`fstat`), and read up to one byte past the
    limit (a size from `stat` can lie: `/dev/zero`, a growing file)."""
    _regular(os.stat(path))
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as f:
        _regular(os.fstat(fd))
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise TrajectoryError(f"larger than {MAX_FILE_BYTES} bytes")
    return data.decode("utf-8")


def _regular(st: os.stat_result) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise TrajectoryError("not a regular file")
