"""First-order branches found in any recording (`find_branches`), tied levels pooled
(`pool`), and the part of the Preisach plane they cover (`coverage`).

**Which samples are a first-order branch.** The temperature estimate of each record is cut at
its turning points (a deadband of `eps_c` against the estimate's own wiggles). A heating
segment is a first-order ascending (FOA) curve when it starts from the cold rest (then it is
the major ascending branch: the wire's memory is wiped there) or when the cooling before it
came down from the hot end of the data (the curve's level is where it turned); a cooling
segment is a first-order descending (FOD) curve when it starts at the hot end (the major
descending branch) or when the heating before it began at the cold rest (a step up from rest
and back down is exactly a FOD curve at the step's temperature). Every other segment is a
higher-order branch: the model predicts it from the first-order curves, it does not shape them.
"Cold" and "hot" are the coldest and hottest estimate over all records, within `tol_c`.

**Tied levels** (several records stepping to the same height, repeated curves, every heating
branch of a bench that starts at ambient) are pooled into one curve: their samples together,
each branch shifted to start where the longest one does at that level.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: The cells per side of the coverage grid over the plane (level, temperature).
COVERAGE_CELLS = 20


@dataclass
class Branch:
    """One first-order branch: its family, level, and the samples from its turning point to
    the next (finite temperature and strain only)."""

    kind: str
    record: str
    level_c: float
    major: bool
    k_start: int
    k_end: int
    temperature_c: np.ndarray
    strain: np.ndarray
    #: The input that brought the wire to its turning point (its level in the input's unit).
    level_input: float
    #: The records pooled into it (one for a branch as found).
    records: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.temperature_c.size)


def turning_points(temps: np.ndarray, eps_c: float) -> list[int]:
    """The indices where the temperature turns (its extrema, confirmed once it has come back
    more than `eps_c`), with the first and last sample."""
    idx = [0]
    direction, hi, lo = 0, 0, 0  # hi / lo: the extrema since the last turn
    for k in range(1, temps.size):
        t = temps[k]
        hi = k if t > temps[hi] else hi
        lo = k if t < temps[lo] else lo
        if direction >= 0 and temps[hi] - t > eps_c:
            if direction == 1:
                idx.append(hi)
            direction, lo = -1, k
        elif direction <= 0 and t - temps[lo] > eps_c:
            if direction == -1:
                idx.append(lo)
            direction, hi = 1, k
    if idx[-1] != temps.size - 1:
        idx.append(temps.size - 1)
    return idx


def find_branches(
    record: str,
    temps: np.ndarray,
    strain: np.ndarray,
    applied: np.ndarray,
    cold_c: float,
    hot_c: float,
    eps_c: float,
) -> list[Branch]:
    """The first-order branches of one record (see the module doc); `cold_c` and `hot_c` are
    the limits of the rest states (the coldest estimate plus the tolerance, the hottest minus
    it)."""
    pts = turning_points(temps, eps_c)
    out = []
    prev: tuple[bool, float] | None = None  # (rising, start temperature) of the last segment
    for a, b in itertools.pairwise(pts):
        rising = temps[b] > temps[a]
        if abs(temps[b] - temps[a]) <= eps_c:
            continue  # a hold: no branch, the memory unchanged
        start = float(temps[a])
        if rising:
            major = start <= cold_c
            first = major or (prev is not None and not prev[0] and prev[1] >= hot_c)
        else:
            major = start >= hot_c
            first = major or (prev is not None and prev[0] and prev[1] <= cold_c)
        prev = (bool(rising), start)
        if not first:
            continue
        seg = slice(a, b + 1)
        t, y = temps[seg], strain[seg]
        keep = np.isfinite(t) & np.isfinite(y)
        if keep.sum() < 2:
            continue
        kind = "foa" if rising else "fod"
        u = float(applied[a])  # the input that brought the wire to the turning point
        out.append(Branch(kind, record, start, major, a, b, t[keep], y[keep], u, (record,)))
    return out


def pool(branches: Sequence[Branch], tie_c: float) -> list[Branch]:
    """One family's branches with levels within `tie_c` of each other pooled (see the module
    doc), by increasing level."""
    ordered = sorted(branches, key=lambda b: b.level_c)
    groups: list[list[Branch]] = []
    for b in ordered:
        if groups and b.level_c - groups[-1][0].level_c <= tie_c:
            groups[-1].append(b)
        else:
            groups.append([b])
    return [_pooled(g) for g in groups]


def _pooled(group: list[Branch]) -> Branch:
    if len(group) == 1:
        return group[0]
    ref = max(group, key=len)
    rising = ref.kind == "foa"
    ts, ys = [], []
    for b in group:
        ts.append(b.temperature_c)
        ys.append(b.strain + (ref.strain[0] - b.strain[0]))
    t, y = np.concatenate(ts), np.concatenate(ys)
    order = np.argsort(t if rising else -t, kind="stable")
    return Branch(
        ref.kind,
        ref.record,
        float(np.median([b.level_c for b in group])),
        any(b.major for b in group),
        ref.k_start,
        ref.k_end,
        t[order],
        y[order],
        float(np.median([b.level_input for b in group])),
        tuple(r for b in group for r in b.records),
    )


def coverage(
    branches: Sequence[Branch], cold_c: float, hot_c: float, cells: int = COVERAGE_CELLS
) -> dict[str, np.ndarray]:
    """Per family, a `cells` x `cells` grid over (level, temperature) from `cold_c` to `hot_c`:
    True where a branch's samples fell (rows: level, columns: temperature)."""
    span = max(hot_c - cold_c, 1e-9)
    out = {k: np.zeros((cells, cells), dtype=bool) for k in ("foa", "fod")}
    for b in branches:
        i = min(cells - 1, max(0, int((b.level_c - cold_c) / span * cells)))
        j = np.clip(((b.temperature_c - cold_c) / span * cells).astype(int), 0, cells - 1)
        out[b.kind][i, j] = True
    return out


def covered_fraction(grid: np.ndarray, kind: str) -> float:
    """The share of a family's reachable half of the plane covered (FOA: temperatures at or
    above the level, FOD: at or below it)."""
    n = grid.shape[0]
    i, j = np.indices((n, n))
    reach = j >= i if kind == "foa" else j <= i
    return float(grid[reach].sum() / reach.sum())
