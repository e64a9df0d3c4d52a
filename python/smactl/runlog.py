"""A run's logged signals as NumPy arrays (SPEC section 6): the input of the figures of merit,
the plots and the report, for `smactl demo` and `smactl replay` alike.

`RunData.from_mcap(path)` reads a log written by `smactl.mcaplog` (zstd chunks, `json` messages,
`jsonschema` schemas, non-finite numbers as `null`). A complete log is read through its summary
index (the seeking reader); a log without a usable summary (a run killed with SIGKILL, a damaged
chunk) is scanned linearly from the start and everything before the damage is kept;
`RunData.recovered` says which happened and how much was read. `RunData.from_messages` builds
the same thing from `(topic, message)` pairs, without a file.

Per actuator, the `/sma/ID/state` and `/sma/ID/control` messages of one period share their `t`;
they are aligned on it, so every array of an actuator has one element per period (a period with
only one of the two, as at the end of a cut log, gets nan / "" for the other's keys).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Statistics
from mcap.stream_reader import StreamReader

from smactl import record
from smactl.mcaplog import decode_message
from smactl.progress import Phase

#: The first (and last) eight bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Keys of `/sma/ID/state` always present in `ActuatorData.state` (nan / "" when not logged).
STATE_KEYS: tuple[str, ...] = record.keys("state")
#: Keys of `/sma/ID/control` always present in `ActuatorData.control`.
CONTROL_KEYS: tuple[str, ...] = record.keys("control")
#: Keys of `/loop` always present in `RunData.loop`.
LOOP_KEYS: tuple[str, ...] = ("t", "period_us", "lateness_us", "overrun", "step_us")
_STRING_KEYS = frozenset({"mode", "fault"})
_BOOL_KEYS = frozenset({"overrun"})
_ACTUATOR_TOPIC = re.compile(r"^/sma/(?P<name>[^/]+)/(?P<kind>state|control)$")

Array = np.ndarray
Columns = dict[str, Array]


class RunLogError(ValueError):
    """A file that cannot be read as a smactl log; the message names the file."""


@dataclass(frozen=True)
class RecoveryInfo:
    """How a log was read: `messages` decoded, `complete` (False for a log cut short or
    damaged: then only a prefix was recovered), and a sentence saying so."""

    messages: int
    complete: bool
    message: str
    bytes_read: int = 0
    bytes_total: int = 0


@dataclass
class ActuatorData:
    """One actuator's signals, one element per period: `state` and `control` dicts of arrays
    keyed as the `/sma/ID/state` and `/sma/ID/control` topics (numbers as float64 with nan for
    missing, `mode`/`fault` as str, `t` in both)."""

    state: Columns
    control: Columns

    def __len__(self) -> int:
        return len(self.state["t"])

    @property
    def t(self) -> Array:
        """Time of each period, seconds since the run began."""
        return self.state["t"]

    def get(self, key: str) -> Array:
        """A signal by key, from `state` first, then `control` (KeyError if in neither)."""
        if key in self.state:
            return self.state[key]
        if key in self.control:
            return self.control[key]
        raise KeyError(
            f"no signal {key!r}; state has {sorted(self.state)}, control has {sorted(self.control)}"
        )

    def reference_key(self) -> str:
        """`strain_true` when the log has it (a simulated plant), else `strain`."""
        return "strain_true" if np.any(np.isfinite(self.state["strain_true"])) else "strain"

    def window(self, t_start: float = -math.inf, t_end: float = math.inf) -> ActuatorData:
        """The periods with `t_start <= t < t_end`."""
        keep = (self.t >= t_start) & (self.t < t_end)
        return ActuatorData(
            {k: v[keep] for k, v in self.state.items()},
            {k: v[keep] for k, v in self.control.items()},
        )


@dataclass
class RunData:
    """Everything one run logged, as arrays (see the module doc)."""

    actuators: dict[str, ActuatorData] = field(default_factory=dict)
    loop: Columns = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    commands: list[dict[str, Any]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    other: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    recovered: RecoveryInfo = field(default_factory=lambda: RecoveryInfo(0, True, "in memory"))
    source: str = "<messages>"

    @property
    def run_info(self) -> dict[str, str]:
        """The `run` metadata record (smactl version, backend, experiment), {} if absent."""
        return self.metadata.get("run", {})

    @property
    def experiment(self) -> str | None:
        """The experiment's name from the `run` metadata, if any."""
        return self.run_info.get("experiment")

    @property
    def attachment_names(self) -> list[str]:
        """Names of the attached files (config, model), in log order."""
        return list(self.attachments)

    def actuator(self, name: str | None = None) -> ActuatorData:
        """One actuator's data; `name=None` means the only one (ValueError if there are
        several or none)."""
        if name is None:
            if len(self.actuators) != 1:
                raise ValueError(f"{self.source}: name one actuator of {sorted(self.actuators)}")
            return next(iter(self.actuators.values()))
        try:
            return self.actuators[name]
        except KeyError:
            raise ValueError(
                f"{self.source}: no actuator {name!r}; the log has {sorted(self.actuators)}"
            ) from None

    @classmethod
    def from_messages(
        cls,
        messages: Iterable[tuple[str, Mapping[str, Any]]],
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: Mapping[str, bytes] | None = None,
        recovered: RecoveryInfo | None = None,
        source: str = "<messages>",
    ) -> RunData:
        """Builds a run from decoded `(topic, message)` pairs in log order (pure)."""
        by_topic: dict[str, list[Mapping[str, Any]]] = {}
        n = 0
        for topic, msg in messages:
            by_topic.setdefault(topic, []).append(msg)
            n += 1
        run = cls(
            loop=columns([], LOOP_KEYS),
            metadata={k: dict(v) for k, v in (metadata or {}).items()},
            attachments=dict(attachments or {}),
            recovered=recovered or RecoveryInfo(n, True, f"{n} messages, in memory"),
            source=source,
        )
        run._fill(by_topic)
        return run

    def _fill(self, by_topic: dict[str, list[Mapping[str, Any]]]) -> None:
        pairs: dict[str, dict[str, list[Mapping[str, Any]]]] = {}
        for topic, msgs in by_topic.items():
            m = _ACTUATOR_TOPIC.match(topic)
            if m:
                pairs.setdefault(m["name"], {})[m["kind"]] = msgs
            elif topic == "/loop":
                self.loop = columns(msgs, LOOP_KEYS)
            elif topic == "/events":
                self.events = [dict(x) for x in msgs]
            elif topic == "/commands":
                self.commands = [dict(x) for x in msgs]
            else:
                self.other[topic] = [dict(x) for x in msgs]
        for name, p in pairs.items():
            self.actuators[name] = _actuator(p.get("state", []), p.get("control", []))

    @classmethod
    def from_mcap(cls, path: str | os.PathLike[str], progress: bool = False) -> RunData:
        """Reads a log file; a damaged or cut log yields the prefix that survived (see
        `recovered`). Raises RunLogError for a file that is not MCAP, OSError if unreadable."""
        p = Path(path)
        size = _check_magic(p)
        with open(p, "rb") as f:
            scan = _read_indexed(f, p, size, progress) if _has_footer(f, size) else None
            if scan is None:
                f.seek(0)
                scan = _read_linear(f, p, size, progress)
        return cls.from_messages(
            scan.messages, scan.metadata, scan.attachments, scan.info, source=str(p)
        )

    @classmethod
    def read_as(cls, path: str | os.PathLike[str], error: type[Exception]) -> RunData:
        """`from_mcap`, with a file that is not a log or cannot be read raised as `error`
        (the caller's own, its message naming the file and why)."""
        try:
            return cls.from_mcap(path)
        except RunLogError as e:
            raise error(str(e)) from None
        except OSError as e:
            raise error(f"{path}: cannot read: {e.strerror or e}") from None


# -- columns and alignment -----------------------------------------------------------------


def _kind_of(key: str, values: Sequence[Any]) -> str:
    if key in _STRING_KEYS:
        return "str"
    if key in _BOOL_KEYS:
        return "bool"
    for v in values:
        if v is None:
            continue
        if isinstance(v, bool):
            return "bool"
        if isinstance(v, int | float):
            return "float"
        return "str" if isinstance(v, str) else "object"
    return "float"


def _to_float(v: Any) -> float:
    if v is None or isinstance(v, str):
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _column(key: str, values: Sequence[Any]) -> Array:
    kind = _kind_of(key, values)
    if kind == "float":
        # NumPy converts numbers and None (as nan) in C; text (which it would parse) and
        # nested values take the per-element path.
        if not any(isinstance(v, str) for v in values):
            try:
                out = np.array(values, dtype=np.float64)
            except (TypeError, ValueError):
                out = None
            if out is not None and out.shape == (len(values),):
                return out
        return np.fromiter((_to_float(v) for v in values), dtype=np.float64, count=len(values))
    if kind == "bool":
        return np.array([bool(v) for v in values], dtype=bool)
    if kind == "str":
        return np.array(["" if v is None else str(v) for v in values], dtype=str)
    out = np.empty(len(values), dtype=object)
    out[:] = list(values)
    return out


def columns(msgs: Sequence[Mapping[str, Any]], required: Sequence[str] = ()) -> Columns:
    """Arrays keyed by message key (every key seen, plus `required`), one element per
    message: numbers as float64 (null -> nan), `mode`/`fault` and other text as str, booleans
    as bool, anything else as object."""
    keys = dict.fromkeys(required)
    for m in msgs:
        keys.update(dict.fromkeys(m))
    return {k: _column(k, [m.get(k) for m in msgs]) for k in keys}


def _sample_keys(ts: Array) -> list[tuple[float, int]]:
    """(t, rank among equal t) for each sample: a key that stays unique with repeated t."""
    seen: dict[float, int] = {}
    out = []
    for t in ts.tolist():
        k = t if math.isfinite(t) else math.inf
        r = seen.get(k, 0)
        seen[k] = r + 1
        out.append((k, r))
    return out


def _spread(cols: Columns, rows: Array, n: int) -> Columns:
    """Columns placed at `rows` of `n`-long arrays, the gaps nan / "" / False."""
    out: Columns = {}
    for k, v in cols.items():
        if v.dtype.kind == "U":
            full = np.full(n, "", dtype=v.dtype)
        elif v.dtype == bool:
            full = np.zeros(n, dtype=bool)
        elif v.dtype == object:
            full = np.full(n, None, dtype=object)
        else:
            full = np.full(n, np.nan)
        full[rows] = v
        out[k] = full
    return out


def _actuator(
    state: Sequence[Mapping[str, Any]], control: Sequence[Mapping[str, Any]]
) -> ActuatorData:
    s, c = columns(state, STATE_KEYS), columns(control, CONTROL_KEYS)
    same = len(s["t"]) == len(c["t"]) and np.array_equal(s["t"], c["t"], equal_nan=True)
    if same and bool(np.all(np.diff(s["t"]) >= 0)):  # a log's usual order: nothing to align
        return ActuatorData(s, c)
    ks, kc = _sample_keys(s["t"]), _sample_keys(c["t"])
    union = sorted(set(ks) | set(kc))
    row = {k: i for i, k in enumerate(union)}
    n = len(union)
    s = _spread(s, np.array([row[k] for k in ks], dtype=np.intp), n)
    c = _spread(c, np.array([row[k] for k in kc], dtype=np.intp), n)
    t = np.array([k[0] for k in union], dtype=np.float64)
    t[~np.isfinite(t)] = np.nan
    s["t"], c["t"] = t, t.copy()
    return ActuatorData(s, c)


# -- reading MCAP ----------------------------------------------------------------------------


@dataclass
class _Scan:
    messages: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    found: int = 0  # message records found, decodable or not
    undecodable: int = 0
    expected: int | None = None  # the summary's message count, when there is one
    info: RecoveryInfo | None = None

    def add(self, topic: str, data: bytes) -> None:
        self.found += 1
        try:
            msg = decode_message(data)
        except (ValueError, UnicodeDecodeError):
            self.undecodable += 1
            return
        if isinstance(msg, dict):
            self.messages.append((topic, msg))
        else:
            self.undecodable += 1

    def last_t(self) -> float:
        for _, m in reversed(self.messages):
            t = _to_float(m.get("t"))
            if math.isfinite(t):
                return t
        return math.nan

    def missing(self) -> str | None:
        """Why the messages found fall short of the summary's count, or None."""
        if self.expected is None or self.found == self.expected:
            return None
        return f"the summary counts {self.expected} messages, the chunks hold {self.found}"

    def skipped(self) -> str:
        return f"; {self.undecodable} undecodable message(s) skipped" if self.undecodable else ""


def _check_magic(p: Path) -> int:
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        what = "empty" if not head else f"starts with {head!r}, expected {MCAP_MAGIC!r}"
        raise RunLogError(f"{p}: not an MCAP file ({what}, {size} bytes)")
    return size


def _has_footer(f: IO[bytes], size: int) -> bool:
    if size < 2 * len(MCAP_MAGIC):
        return False
    f.seek(size - len(MCAP_MAGIC))
    return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _bar(progress: bool, total: int | None, unit: str, desc: str) -> Phase:
    return Phase(desc, total, unit, enabled=progress)


def _read_indexed(f: IO[bytes], p: Path, size: int, progress: bool) -> _Scan | None:
    """Read through the summary index; None if there is none, or if any chunk is damaged or
    the messages found fall short of the summary's count (the linear scan then says what
    survived)."""
    scan = _Scan()
    try:
        f.seek(0)
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            return None
        scan.expected = summary.statistics.message_count if summary.statistics else None
        with _bar(progress, scan.expected, "msg", p.name) as bar:
            for _, channel, message in reader.iter_messages(log_time_order=False):
                scan.add(channel.topic, message.data)
                bar.advance(1)
        scan.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        scan.attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
    except Exception:  # a damaged index or chunk
        return None
    if scan.missing():
        return None
    n = len(scan.messages)
    msg = f"{p}: complete, {n} messages read through the index{scan.skipped()}"
    scan.info = RecoveryInfo(n, True, msg, size, size)
    return scan


def _records(f: IO[bytes]) -> Iterator[Any]:
    yield from StreamReader(f, validate_crcs=True).records


def _read_linear(f: IO[bytes], p: Path, size: int, progress: bool) -> _Scan:
    """Scan records from the start (the non-seeking path), keeping everything before the
    first error."""
    scan = _Scan()
    channels: dict[int, str] = {}
    error: str | None = None
    footer = False
    done = 0
    with _bar(progress, size, "B", p.name) as bar:
        try:
            for i, rec in enumerate(_records(f)):
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    scan.add(channels[rec.channel_id], rec.data)
                elif isinstance(rec, Metadata):
                    scan.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    scan.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Statistics):
                    scan.expected = rec.message_count
                elif isinstance(rec, Footer):
                    footer = True
                if i % 1024 == 0:
                    bar.advance(f.tell() - done)
                    done = f.tell()
        except Exception as err:  # the cut or the damage: keep what came before it
            error = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
    scan.info = _linear_info(scan, p, size, min(f.tell(), size), error or scan.missing(), footer)
    return scan


def _linear_info(
    scan: _Scan, p: Path, size: int, pos: int, error: str | None, footer: bool
) -> RecoveryInfo:
    n = len(scan.messages)
    if error is None and footer:
        msg = f"{p}: complete, {n} messages read linearly (no summary index){scan.skipped()}"
        return RecoveryInfo(n, True, msg, size, size)
    t = scan.last_t()
    upto = f" (the last at t = {t:.3f} s)" if math.isfinite(t) else ""
    msg = (
        f"{p}: incomplete log (cut short or damaged: {error or 'no footer'}); recovered "
        f"{n} messages{upto} by a linear scan of {size} bytes{scan.skipped()}"
    )
    return RecoveryInfo(n, False, msg, pos, size)
