"""CSV and TSV files (also gzip-compressed, `.csv.gz`): a header row naming the columns, then
one row per time stamp. Lines before the header that begin with `#` are comments. An empty
cell is no sample (a slower channel in a faster logger's rows); `nan` is an invalid sample."""

from __future__ import annotations

import csv
import gzip
import io
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smactl.importing.errors import ImportDataError
from smactl.importing.sources.columns import Column, missing
from smactl.progress import Phase

#: Rows between two updates of the progress bar.
_EVERY = 20000


def _header(reader: Sequence[str] | None, path: Path) -> list[str]:
    if reader is None:
        raise ImportDataError(f"{path}: empty file (expected a header row naming the columns)")
    return [c.strip() for c in reader]


def _columns(header: list[str], delimiter: str) -> str:
    """How many columns, with a hint when one header cell holds another delimiter."""
    out = f"{len(header)} column(s)"
    if len(header) == 1:
        other = [d for d in (",", "\t", ";", "|") if d != delimiter and d in header[0]]
        if other:
            out += f" (delimiter {delimiter!r}: is it {other[0]!r}? set delimiter)"
    return out


def _numbers(path: Path, name: str, cells: list[str], first_row: int) -> Column:
    text = np.char.strip(np.array(cells, dtype=str)) if cells else np.array([], dtype=str)
    present = text != ""
    values = np.full(text.shape, np.nan)
    try:
        values[present] = text[present].astype(np.float64)
    except ValueError:
        for i, cell in enumerate(text.tolist()):
            try:
                float(cell) if cell else None
            except ValueError:
                hint = " (a units row? skip it with skip_rows = 1)" if i == 0 else ""
                raise ImportDataError(
                    f"{path}: row {first_row + i}, column {name!r}: {cell!r} is not a number" + hint
                ) from None
        raise
    return Column(values, present)


@dataclass(frozen=True)
class TextFormat:
    """How a CSV/TSV file is written: its delimiter, the rows after the header to skip (a units
    row) and its text encoding."""

    delimiter: str = ","
    skip_rows: int = 0
    encoding: str = "utf-8"


def read_delimited(
    path: Path, names: Sequence[str], fmt: TextFormat, progress: bool = False
) -> dict[str, Column]:
    """The columns `names` of a CSV/TSV file; ImportDataError naming the file and listing its
    columns when one is not there, or saying why the file is not readable text."""
    try:
        return _read(path, names, fmt, progress)
    except UnicodeDecodeError as e:
        raise ImportDataError(
            f"{path}: not {fmt.encoding} text (byte {e.start} of the text: {e.reason}); expected "
            "a CSV file with a header row (another encoding? set encoding, e.g. 'latin-1')"
        ) from None
    except csv.Error as e:
        raise ImportDataError(f"{path}: not a readable CSV file: {e}") from None
    except (EOFError, zlib.error, gzip.BadGzipFile) as e:
        raise ImportDataError(f"{path}: a damaged gzip file: {e}") from None


def _read(path: Path, names: Sequence[str], fmt: TextFormat, progress: bool) -> dict[str, Column]:
    delimiter = fmt.delimiter
    size = path.stat().st_size
    with open(path, "rb") as raw:
        stream = gzip.GzipFile(fileobj=raw) if path.name.lower().endswith(".gz") else raw
        text = io.TextIOWrapper(
            stream, encoding="utf-8-sig" if fmt.encoding == "utf-8" else fmt.encoding, newline=""
        )
        lines = iter(text)
        row_no = 0
        header_line = None
        for line in lines:
            row_no += 1
            if line.strip() and not line.lstrip().startswith("#"):
                header_line = line
                break
        header = _header(
            next(csv.reader([header_line], delimiter=delimiter)) if header_line else None, path
        )
        index = {}
        for name in names:
            if name not in header:
                raise missing(path, "column", name, header, _columns(header, delimiter))
            index[name] = header.index(name)
        cells: dict[str, list[str]] = {n: [] for n in names}
        for _ in range(fmt.skip_rows):
            next(lines, None)
        first = row_no + 1 + fmt.skip_rows
        bar = Phase(path.name, size, "B", enabled=progress)
        with bar:
            for i, row in enumerate(csv.reader(lines, delimiter=delimiter)):
                if not row:
                    continue
                for name, j in index.items():
                    cells[name].append(row[j] if j < len(row) else "")
                if i % _EVERY == 0:
                    bar.update(raw.tell())
            bar.update(size)
    return {name: _numbers(path, name, cells[name], first) for name in names}
