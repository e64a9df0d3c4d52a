"""`smactl export LOG... --parquet DIR`: smactl logs as Parquet tables, one per topic, for the
tools people query runs with (DuckDB, Polars, pandas, Spark).

Each topic of every log given becomes rows of one table, `DIR/TOPIC.parquet` (the topic's
name without its leading slash, `/` as `.`: `/sma/wire1/state` -> `sma.wire1.state.parquet`),
with two columns first: `run` (which log: its file name without `.mcap`, or its path when two
logs share a name) and `log_time_ns` (the message's MCAP log time), then the message's fields.
A field's type comes from the topic's JSON schema where the schema says it (so a column that is
null in one run keeps its type), else from the values: integers, numbers, text, booleans, lists
of numbers; anything else (an object, a mixed list) as its JSON text. A field a message leaves
out (a value not known) is null. `DIR/runs.parquet` has one row per log: `run`, `path`,
`complete` (False for a log cut short by a killed run: then its rows end where it was cut),
`messages`, each key of its `run` metadata record as a column of text (`experiment`,
`backend`, `controller`, `seed`, ...; null for a log without it), and all its metadata records
as JSON text (`metadata`).

pyarrow comes from the `parquet` extra and is imported only here, on first use.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smactl.mcaplog import read_log

#: The extra that brings pyarrow.
EXTRA = "parquet"
#: The table of the logs themselves (no topic is named so: topics start with `/`).
RUNS_TABLE = "runs"
#: The columns every topic's table starts with.
KEY_COLUMNS = ("run", "log_time_ns")


class ExportError(ValueError):
    """A log or an output that cannot be exported (the message names the file); `usage`: the
    command line's doing (a path that is not there, an output there already), not the file's."""

    def __init__(self, message: str, usage: bool = False) -> None:
        super().__init__(message)
        self.usage = usage


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportError(f"Parquet export needs pyarrow: pip install 'smactl[{EXTRA}]'") from None
    return pa, pq


def table_name(topic: str) -> str:
    """A topic's table (file stem): `/sma/wire1/state` -> `sma.wire1.state`."""
    name = topic.strip("/").replace("/", ".")
    return name or "_"


def find_logs(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """The logs named: files as given, a folder as the `*.mcap` files in it (sorted, not
    recursing). ExportError for a path that is neither, or a folder without a log."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise ExportError(f"{p}: a folder without any .mcap log", usage=True)
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise ExportError(f"{p}: no such log file or folder", usage=True)
    return list(dict.fromkeys(out))


def run_names(logs: Sequence[Path]) -> list[str]:
    """Each log's `run` value: its file stem, or its path where two logs share a stem."""
    stems = [p.stem for p in logs]
    return [s if stems.count(s) == 1 else str(p) for s, p in zip(stems, logs, strict=True)]


@dataclass
class _Topic:
    """One topic's rows gathered over every log, column by column."""

    columns: dict[str, list[Any]] = field(default_factory=lambda: {k: [] for k in KEY_COLUMNS})
    types: dict[str, str] = field(default_factory=dict)
    rows: int = 0

    def add(self, run: str, log_time_ns: int, msg: Mapping[str, Any]) -> None:
        self.columns["run"].append(run)
        self.columns["log_time_ns"].append(log_time_ns)
        for key, value in msg.items():
            col = self.columns.get(key)
            if col is None:
                col = self.columns[key] = [None] * self.rows
            col.append(value)
        self.rows += 1
        for col in self.columns.values():
            if len(col) < self.rows:
                col.append(None)


#: JSON schema types as Arrow types (by name, for pyarrow's constructors).
_SCHEMA_TYPES = {"number": "float64", "integer": "int64", "string": "string", "boolean": "bool"}


def _declared(schema: Mapping[str, Any] | None) -> dict[str, str]:
    """The Arrow type of each field a topic's JSON schema types: scalars, and arrays of
    numbers as `list`."""
    out: dict[str, str] = {}
    props = (schema or {}).get("properties", {})
    for key, prop in props.items() if isinstance(props, Mapping) else ():
        kind = prop.get("type") if isinstance(prop, Mapping) else None
        if isinstance(kind, str) and kind in _SCHEMA_TYPES:
            out[key] = _SCHEMA_TYPES[kind]
        elif kind == "array" and (prop.get("items") or {}).get("type") == "number":
            out[key] = "list"
    return out


def _inferred(values: Sequence[Any]) -> str:
    """The Arrow type a column's values fit (`json`: none does, kept as JSON text)."""
    seen = {type(v) for v in values if v is not None}
    if not seen:
        return "float64"
    if seen <= {bool}:
        return "bool"
    if seen <= {int}:
        return "int64"
    if seen <= {int, float}:
        return "float64"
    if seen <= {str}:
        return "string"
    if seen <= {list} and all(
        x is None or (isinstance(x, int | float) and not isinstance(x, bool))
        for v in values
        if v is not None
        for x in v
    ):
        return "list"
    return "json"


def _array(pa: Any, values: list[Any], kind: str) -> Any:
    """One column as an Arrow array of `kind`; a value that does not fit it (a log whose
    schema says otherwise) as null rather than a failed export."""
    if kind == "json":
        return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())
    if kind == "list":
        return pa.array(
            [
                [None if x is None else float(x) for x in v] if isinstance(v, list) else None
                for v in values
            ],
            pa.list_(pa.float64()),
        )
    return pa.array([_scalar(v, kind) for v in values], getattr(pa, _ARROW[kind])())


#: The pyarrow type constructor of each scalar kind.
_ARROW = {"float64": "float64", "int64": "int64", "string": "string", "bool": "bool_"}


def _scalar(v: Any, kind: str) -> Any:
    """`v` as a value of column kind `kind`, or None when it is not one."""
    number = isinstance(v, int | float) and not isinstance(v, bool)
    if kind == "float64":
        return float(v) if number else None
    if kind == "int64":
        return v if number and isinstance(v, int) else None
    if kind == "string":
        return v if isinstance(v, str) else None
    return v if isinstance(v, bool) else None


@dataclass(frozen=True)
class ExportResult:
    """What `export_parquet` wrote: each table's file and row count, the logs read, and
    those that were cut short (read up to where they were cut)."""

    tables: dict[str, tuple[Path, int]]
    logs: list[Path]
    incomplete: list[Path]


def export_parquet(
    logs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str], force: bool = False
) -> ExportResult:
    """Writes every topic of `logs` (files or folders of them, `find_logs`) as one Parquet
    table in `out_dir` (see the module doc). A table that exists is refused unless `force`.
    ExportError names the file at fault."""
    pa, pq = _pyarrow()
    paths = find_logs(logs)
    if not paths:
        raise ExportError("no log given", usage=True)
    topics: dict[str, _Topic] = {}
    declared: dict[str, dict[str, str]] = {}
    runs: dict[str, list[Any]] = {k: [] for k in ("run", "path", "complete", "messages")}
    runs["metadata"] = []
    incomplete = []
    meta: list[dict[str, str]] = []
    for path, run in zip(paths, run_names(paths), strict=True):
        try:
            contents = read_log(path)
        except OSError as err:
            raise ExportError(f"{path}: cannot read: {err.strerror or err}") from err
        if not contents.complete and not contents.messages:
            raise ExportError(f"{path}: not an MCAP log ({contents.error})")
        if not contents.complete:
            incomplete.append(path)
        for topic, schema_name in contents.topic_schemas.items():
            types = _declared(contents.schemas.get(schema_name))
            declared.setdefault(topic, {}).update(types)
        for m in contents.messages:
            topics.setdefault(m.topic, _Topic()).add(run, m.log_time_ns, m.data)
        runs["run"].append(run)
        runs["path"].append(str(path))
        runs["complete"].append(contents.complete)
        runs["messages"].append(len(contents.messages))
        runs["metadata"].append(json.dumps(contents.metadata, sort_keys=True))
        meta.append(contents.metadata.get("run", {}))
    out = Path(out_dir)
    names: dict[str, str] = {}
    for topic in topics:
        other = names.setdefault(table_name(topic), topic)
        if other != topic or table_name(topic) == RUNS_TABLE:
            raise ExportError(f"topics {other!r} and {topic!r} would share one table")
    files = {name: out / f"{name}.parquet" for name in [RUNS_TABLE, *names]}
    if not force:
        there = [str(f) for f in files.values() if f.exists()]
        if there:
            raise ExportError(f"{there[0]}: exists (use --force to overwrite)", usage=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ExportError(f"{out}: cannot create the folder: {err.strerror or err}") from err
    written: dict[str, tuple[Path, int]] = {}
    for key in dict.fromkeys(k for m in meta for k in m):
        if key not in runs:
            runs[key] = [m.get(key) for m in meta]
    tables = {RUNS_TABLE: pa.table(runs)}
    for name, topic in names.items():
        t = topics[topic]
        kinds = {**{k: _inferred(v) for k, v in t.columns.items()}, **declared.get(topic, {})}
        kinds["run"], kinds["log_time_ns"] = "string", "int64"
        arrays = {k: _array(pa, v, kinds[k]) for k, v in t.columns.items()}
        tables[name] = pa.table(arrays)
    for name, table in tables.items():
        try:
            pq.write_table(table, files[name], compression="zstd")
        except OSError as err:
            raise ExportError(f"{files[name]}: cannot write: {err.strerror or err}") from err
        written[name] = (files[name], table.num_rows)
    return ExportResult(written, paths, incomplete)
