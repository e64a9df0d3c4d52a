"""What every reader gives back: a named channel's samples (`Samples`) and a column of numbers
with the cells that hold nothing (`Column`), plus the wording the readers' errors share."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smactl.importing.errors import ImportDataError

#: How many of a file's names an error lists before "... and N more".
_LISTED = 40


@dataclass(frozen=True)
class Column:
    """One column or variable as numbers: `values` (NaN where the file says nan) and `present`
    (False where a cell is empty or null: no sample there, as in a slower channel's rows of a
    faster logger's CSV)."""

    values: np.ndarray
    present: np.ndarray

    @staticmethod
    def full(values: np.ndarray) -> Column:
        """A column with a value in every cell."""
        v = np.asarray(values, dtype=np.float64)
        return Column(v, np.ones(v.shape, dtype=bool))


@dataclass(frozen=True)
class Samples:
    """One channel as read: times (in the file's time unit, or seconds when `seconds`) and
    values, present samples only, in file order; `where` names it in messages."""

    t: np.ndarray
    v: np.ndarray
    where: str
    seconds: bool = False


def listing(names: Iterable[str]) -> str:
    """A file's names for an error message: `a, b, c` (at most 40, then how many more)."""
    names = list(names)
    if not names:
        return "nothing"
    shown = ", ".join(names[:_LISTED])
    more = len(names) - _LISTED
    return shown + (f" ... and {more} more" if more > 0 else "")


def missing(path: Path, what: str, name: str, held: Iterable[str], kind: str) -> ImportDataError:
    """The error for a column/variable/topic the file does not have, listing what it has."""
    return ImportDataError(f"{path}: no {what} {name!r}; the file holds {kind}: {listing(held)}")


def paired(path: Path, time: Column, value: Column, time_name: str, name: str) -> Samples:
    """A value column and its time column as samples: equal lengths, the cells where both
    are present (a present value needs a time)."""
    if time.values.shape != value.values.shape:
        raise ImportDataError(
            f"{path}: {name!r} has {value.values.size} values but its time {time_name!r} has "
            f"{time.values.size}: a channel's values and times must have the same length"
        )
    keep = value.present & time.present & np.isfinite(time.values)
    lost = int(np.count_nonzero(value.present & ~keep))
    if lost:
        raise ImportDataError(
            f"{path}: {lost} value(s) of {name!r} have no time in {time_name!r} (empty or nan)"
        )
    where = f"{name!r} (time {time_name!r}) of {path}"
    return Samples(time.values[keep], value.values[keep], where)
