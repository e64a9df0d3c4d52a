"""Parquet files through pyarrow, imported only then (the `parquet` extra). A null cell is no
sample, a NaN an invalid one; a timestamp column is read as seconds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smactl.importing.errors import ImportDataError
from smactl.importing.sources.columns import Column, missing

#: The extra that brings pyarrow.
EXTRA = "parquet"


def _pyarrow(path: Path) -> Any:
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq
    except ImportError:
        raise ImportDataError(
            f"{path}: a Parquet file needs pyarrow: pip install 'smactl[{EXTRA}]'"
        ) from None
    return pa, pc, pq


def read_parquet(path: Path, names: Sequence[str]) -> tuple[dict[str, Column], set[str]]:
    """The columns `names` of a Parquet file, and the names of those that were timestamps
    (read as seconds)."""
    pa, pc, pq = _pyarrow(path)
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as e:
        raise ImportDataError(f"{path}: not a readable Parquet file: {e}") from e
    held = [f"{f.name} ({f.type})" for f in schema]
    for name in names:
        if name not in schema.names:
            raise missing(path, "column", name, held, f"{len(held)} column(s)")
    try:
        table = pq.read_table(path, columns=list(dict.fromkeys(names)))
    except (OSError, pa.ArrowException) as e:
        raise ImportDataError(f"{path}: a damaged Parquet file: {e}") from e
    out: dict[str, Column] = {}
    stamps: set[str] = set()
    for name in names:
        col = table.column(name)
        if pa.types.is_timestamp(col.type):
            ns = col.cast(pa.timestamp("ns")).cast(pa.int64())
            values = ns.to_numpy(zero_copy_only=False).astype(np.float64) * 1e-9
            stamps.add(name)
        elif pa.types.is_integer(col.type) or pa.types.is_floating(col.type):
            values = col.cast(pa.float64()).to_numpy(zero_copy_only=False)
        else:
            raise ImportDataError(f"{path}: column {name!r} is {col.type}, expected numbers")
        present = pc.is_valid(col).to_numpy(zero_copy_only=False)
        values = np.where(present, values, np.nan)
        out[name] = Column(np.asarray(values, dtype=np.float64), np.asarray(present, dtype=bool))
    return out, stamps
