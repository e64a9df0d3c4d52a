"""MATLAB `.mat` files: v5 (and v4/v6/v7) through `scipy.io.loadmat`, v7.3 (HDF5) through
h5py, imported only then (the `mat73` extra). A variable is named by its path: `pos` at the top,
`run1.pos` for field `pos` of struct `run1` (or HDF5 group `run1`); `group` is put in front of
every name. A vector may be a row or a column; of a matrix, name a column or a row as MATLAB
indexes it (`data(:,2)`, 1-based)."""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smactl.importing.errors import ImportDataError
from smactl.importing.sources.columns import Column, missing

#: What an HDF5 file begins with (after MATLAB's 512-byte header).
_HDF5 = b"\x89HDF\r\n\x1a\n"
#: A matrix's column or row as MATLAB indexes it: `data(:,2)`, `data(3,:)`.
_INDEX = re.compile(r"^(?P<var>[^()]+)\(\s*(?P<rows>:|\d+)\s*,\s*(?P<cols>:|\d+)\s*\)$")
#: The extra that brings h5py.
EXTRA = "mat73"


def _is_v73(path: Path) -> bool:
    with open(path, "rb") as f:
        head = f.read(520)
    return head[512:520] == _HDF5 or head[:8] == _HDF5


def _walk(prefix: str, obj: Any) -> Iterator[tuple[str, Any]]:
    """(path, leaf) of everything in a loadmat(simplify_cells=True) dict."""
    for key, value in obj.items():
        if key.startswith("__"):
            continue
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            yield from _walk(f"{name}.", value)
        else:
            yield name, value


def _describe(value: Any) -> str:
    a = np.asarray(value) if not isinstance(value, str) else None
    if a is None or a.dtype == object:
        return type(value).__name__
    return f"{a.dtype.name} {'x'.join(map(str, a.shape)) or 'scalar'}"


def _vector(path: Path, name: str, value: Any, shape_text: str) -> Column:
    try:
        a = np.asarray(value)
        if a.dtype.kind not in "iufb":
            raise TypeError
    except (TypeError, ValueError):
        raise ImportDataError(
            f"{path}: variable {name!r} is {shape_text}, expected a numeric vector"
        ) from None
    if a.ndim > 1 and sum(d > 1 for d in a.shape) > 1:
        raise ImportDataError(
            f"{path}: variable {name!r} is a {shape_text} matrix, expected a vector (name a "
            f"column: {name}(:,1))"
        )
    return Column.full(a.astype(np.float64).ravel())


def _read_v5(path: Path, names: Sequence[str]) -> dict[str, tuple[Any, str]]:
    from scipy.io import loadmat
    from scipy.io.matlab import MatReadError

    try:
        contents = loadmat(path, simplify_cells=True)
    except NotImplementedError as e:  # a version scipy does not read (v7.3 is found before)
        raise ImportDataError(f"{path}: a MAT file scipy cannot read: {e}") from e
    except (MatReadError, Exception) as e:  # scipy's many ways of failing on a damaged file
        raise ImportDataError(f"{path}: not a readable MAT file: {type(e).__name__}: {e}") from e
    leaves = dict(_walk("", contents))
    out = {}
    for name in names:
        if name not in leaves:
            held = [f"{k} ({_describe(v)})" for k, v in leaves.items()]
            raise missing(path, "variable", name, held, f"{len(held)} variable(s)")
        out[name] = (leaves[name], _describe(leaves[name]))
    return out


def _read_v73(path: Path, names: Sequence[str]) -> dict[str, tuple[Any, str]]:
    try:
        import h5py
    except ImportError:
        raise ImportDataError(
            f"{path}: a MATLAB v7.3 (HDF5) file needs h5py: pip install 'smactl[{EXTRA}]' "
            "(or save it in MATLAB with -v7)"
        ) from None
    try:
        return _read_h5(h5py, path, names)
    except OSError as e:
        raise ImportDataError(f"{path}: not a readable MATLAB v7.3 (HDF5) file: {e}") from e


def _read_h5(h5py: Any, path: Path, names: Sequence[str]) -> dict[str, tuple[Any, str]]:
    out = {}
    with h5py.File(path, "r") as f:
        datasets: dict[str, Any] = {}

        def visit(key: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset) and not key.startswith("#"):
                datasets[key.replace("/", ".")] = obj

        f.visititems(visit)
        for name in names:
            ds = datasets.get(name)
            if ds is None:
                held = [
                    f"{k} ({d.dtype.name} {'x'.join(map(str, d.shape[::-1]))})"
                    for k, d in datasets.items()
                ]
                raise missing(path, "variable", name, held, f"{len(held)} variable(s)")
            # HDF5 holds MATLAB's arrays transposed: back to MATLAB's rows and columns.
            value = np.asarray(ds[()]).T
            out[name] = (value, f"{ds.dtype.name} {'x'.join(map(str, value.shape))}")
    return out


def _select(path: Path, name: str, value: Any, shape: str, index: tuple[str, str]) -> Any:
    """`value(rows, cols)` as MATLAB indexes it (1-based, `:` for all), one of them `:`."""
    a = np.asarray(value)
    if a.ndim != 2:
        raise ImportDataError(f"{path}: variable {name!r} is {shape}, not a matrix to index")
    rows, cols = index
    if (rows == ":") == (cols == ":"):
        raise ImportDataError(
            f"{path}: {name}({rows},{cols}): name one column (v(:,j)) or one row (v(i,:))"
        )
    axis, j = (1, int(cols)) if rows == ":" else (0, int(rows))
    if not 1 <= j <= a.shape[axis]:
        what = "column" if axis == 1 else "row"
        raise ImportDataError(
            f"{path}: {name}({rows},{cols}): {what} {j} of a {shape} matrix (1 .. {a.shape[axis]})"
        )
    return a[:, j - 1] if axis == 1 else a[j - 1, :]


def read_mat(path: Path, names: Sequence[str], group: str | None = None) -> dict[str, Column]:
    """The variables `names` (inside struct `group` if given) of a MAT file, keyed by the
    names asked for; `data(:,2)` is the second column of matrix `data` (MATLAB's indexing)."""
    parsed = {}
    for n in names:
        m = _INDEX.match(n)
        var, index = (m["var"], (m["rows"], m["cols"])) if m else (n, None)
        parsed[n] = (f"{group}.{var}" if group else var, index)
    reader = _read_v73 if _is_v73(path) else _read_v5
    got = reader(path, list(dict.fromkeys(v for v, _ in parsed.values())))
    out = {}
    for n, (var, index) in parsed.items():
        value, shape = got[var]
        if index is not None:
            value = _select(path, var, value, shape, index)
        out[n] = _vector(path, n, value, shape)
    return out
