"""The mapping file of `smactl import`: which column or variable of a recording is time, input,
output (and optionally current, voltage, temperature), their units, how a position becomes a
strain, and the records to cut (docs/bench.md, "The mapping file", explains every key).

Validated like the daemon's config (`smactl.config`): strict types, unknown keys are errors,
and every problem of the file is reported at once with its dotted key, the value found and the
reason (`ConfigError`). The channel tables at the top (`[input]`, `[output]`, ...) hold what
every record shares; a record's own `[record.input]` ... table overrides single keys for that
record, and the result is checked per record (`record[2].output.unit = ...`).

Relative paths (`file`, `out`) are relative to the mapping file's folder.
"""

from __future__ import annotations

import codecs
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from smactl.config.parse import parse_toml
from smactl.config.problems import MISSING, ConfigError, Problem, from_validation
from smactl.importing.units import (
    CURRENT_UNITS,
    INPUT_UNITS,
    OUTPUT_UNITS,
    TEMPERATURE_OFFSETS,
    TIME_UNITS,
    VOLTAGE_UNITS,
    choices,
)


def _expanded(path: Path) -> Path:
    """`path` with `~` or `~user` expanded (a problem of the key when there is no such user)."""
    try:
        return path.expanduser()
    except RuntimeError as err:
        raise ValueError(f"cannot expand {path.parts[0]!r}: no such user or home") from err


#: A file or folder named in the mapping (relative ones are anchored at the mapping's folder).
FilePath = Annotated[Path, AfterValidator(_expanded)]
Number = Annotated[float, Strict()]
Boolean = Annotated[bool, Strict()]
Integer = Annotated[int, Strict()]


def _encoding(name: str) -> str:
    """A text encoding Python knows, by its canonical name."""
    try:
        info = codecs.lookup(name)
    except LookupError:
        raise ValueError("unknown text encoding (e.g. 'utf-8', 'latin-1', 'cp1252')") from None
    if not getattr(info, "_is_text_encoding", True):  # rot13, base64: codecs, not encodings
        raise ValueError(f"{info.name!r} is a codec, not a text encoding")
    return info.name


Encoding = Annotated[str, Strict(), AfterValidator(_encoding)]
String = Annotated[str, Strict()]

#: Record and actuator names: they become file names and topic segments (`/sma/NAME/state`).
NAME_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
#: The formats a record's file can be in.
Format = Literal["csv", "tsv", "mat", "parquet", "mcap"]
FORMATS: tuple[str, ...] = ("csv", "tsv", "mat", "parquet", "mcap")
#: File name endings and the format they mean (`.gz` of a CSV/TSV is read through gzip).
EXTENSIONS: dict[str, str] = {
    ".csv": "csv",
    ".csv.gz": "csv",
    ".tsv": "tsv",
    ".tab": "tsv",
    ".tsv.gz": "tsv",
    ".mat": "mat",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".mcap": "mcap",
}
#: The channel tables, in the order they are reported.
CHANNELS: tuple[str, ...] = (
    "time",
    "input",
    "output",
    "current",
    "voltage",
    "temperature",
    "supply",
)
#: Largest strain a re-zeroed record may be set to (the config's STRAIN_LIMIT).
_STRAIN_LIMIT = 0.1


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class TimeSpec(_Table):
    """`[time]`: the time column every channel uses unless it names its own."""

    column: String | None = Field(
        None,
        description="The time column (CSV, Parquet) or variable (MAT). Left out for MCAP, where "
        "each message's log time is used unless a channel names a `time` field.",
    )
    unit: Literal["s", "ms", "us", "ns"] = Field("s", description="Unit of every time column.")


class ChannelSpec(_Table):
    """What every channel table has: where its values are and which clock they are on."""

    column: String | None = Field(
        None,
        description="The column (CSV, Parquet) or variable (MAT; `a.b` is field b of struct a).",
    )
    topic: String | None = Field(None, description="MCAP: the topic of the messages.")
    field: String | None = Field(
        None, description="MCAP: the value's path in a JSON message (`a.b`, `a[0]`)."
    )
    file: FilePath | None = Field(
        None, description="Another file than the record's (a second logger), same format."
    )
    time: String | None = Field(
        None,
        description="This channel's own time column (another rate); MCAP: a field of the same "
        "message (default: the message's log time).",
    )
    time_unit: Literal["s", "ms", "us", "ns"] | None = Field(
        None, description="The unit of this channel's own time column (default: [time] unit)."
    )
    clock_offset_s: Number = Field(
        0.0,
        description="Seconds added to this channel's time stamps to put them on the record's "
        "clock (a logger whose clock is behind by 0.2 s: 0.2).",
    )
    max_gap_s: Number | None = Field(
        None,
        gt=0.0,
        description="Samples further apart than this are a gap (periods in it are invalid). "
        "Default: 2.5 times the channel's median sampling interval.",
    )


class _KindUnits(ChannelSpec):
    """A channel whose units depend on its kind (the input) or quantity (the output), the
    field declared before `unit`."""

    CHANNEL: ClassVar[str]
    KIND_KEY: ClassVar[str]
    UNITS: ClassVar[dict[str, dict[str, float]]]

    @field_validator("unit", check_fields=False)
    @classmethod
    def _unit(cls, unit: str, info: ValidationInfo) -> str:
        kind = info.data.get(cls.KIND_KEY)
        units = cls.UNITS.get(str(kind), {})
        if kind is not None and unit not in units:
            raise ValueError(f"not one of the {kind} {cls.CHANNEL}'s units: {choices(units)}")
        return unit


class InputSpec(_KindUnits):
    """`[input]`: the driver's command, in its own unit."""

    CHANNEL = "input"
    KIND_KEY = "kind"
    UNITS = INPUT_UNITS

    kind: Literal["current", "voltage", "pwm", "power"] = Field(
        description="current | voltage | pwm (the PWM duty of a supply voltage) | power "
        "(the names of `[[actuator]] input`)."
    )
    unit: String = Field(
        description="current: A, mA; voltage: V, mV; pwm: fraction (a duty 0-1), %; power: W, mW."
    )
    supply_v: Number | None = Field(
        None,
        gt=0.0,
        le=100.0,
        description="pwm: the supply voltage the PWM switches, V (the model's; a logged "
        "`[supply]` channel corrects each period to it).",
    )

    @model_validator(mode="after")
    def _supply(self) -> InputSpec:
        if self.supply_v is not None and self.kind != "pwm":
            raise ValueError(f"supply_v is for a pwm input, not a {self.kind} one")
        return self


class OutputSpec(_KindUnits):
    """`[output]`: the measured strain, position or position-sensor voltage, and how it
    becomes smactl's strain: `strain = sign * (scale * x + offset_m) / gauge_length_m` for a
    position or voltage `x` (in m or V), `strain = sign * x` for a strain."""

    CHANNEL = "output"
    KIND_KEY = "quantity"
    UNITS = OUTPUT_UNITS

    quantity: Literal["strain", "position", "voltage"] = Field(
        description="strain | position | voltage (a position sensor's output)."
    )
    unit: String = Field(description="strain: fraction, %; position: m, mm, um; voltage: V, mV.")
    scale: Number | None = Field(
        None,
        description="position: a factor (default 1, e.g. a lever ratio); voltage: metres per "
        "volt (required).",
    )
    offset_m: Number = Field(0.0, description="position or voltage: metres added after scale.")
    sign: Literal[1, -1] = Field(
        1, description="+1 or -1: choose it so that a longer wire gives a larger strain."
    )
    gauge_length_m: Number | None = Field(
        None, gt=0.0, description="position or voltage: the wire's length, m (required)."
    )
    zero: Literal["none", "first", "window"] = Field(
        "none",
        description="Re-zeroing per record: none, first (the first valid sample) or window "
        "(the mean over zero_window_s).",
    )
    zero_window_s: list[Number] | None = Field(
        None,
        min_length=2,
        max_length=2,
        description="zero = window: [start, end] in seconds since the record's start.",
    )
    zero_strain: Number = Field(
        0.0,
        ge=-_STRAIN_LIMIT,
        le=_STRAIN_LIMIT,
        description="The strain the re-zeroing reference is set to (e.g. the cold wire's).",
    )

    @model_validator(mode="after")
    def _conversion(self) -> OutputSpec:
        if self.quantity == "strain":
            given = [k for k in ("scale", "gauge_length_m") if getattr(self, k) is not None] + (
                ["offset_m"] if self.offset_m != 0.0 else []
            )
            if given:
                raise ValueError(f"{', '.join(given)}: only for a position or voltage output")
        else:
            if self.gauge_length_m is None:
                raise ValueError(
                    f"a {self.quantity} output needs gauge_length_m (the wire's length, m)"
                )
            if self.quantity == "voltage" and self.scale is None:
                raise ValueError("a voltage output needs scale (metres per volt)")
            if self.scale == 0.0:
                raise ValueError("scale must not be 0")
        if self.zero == "window":
            w = self.zero_window_s
            if w is None:
                raise ValueError("zero = 'window' needs zero_window_s = [start, end]")
            if not w[0] < w[1]:
                raise ValueError(f"zero_window_s = {w}: the start must be before the end")
        elif self.zero_window_s is not None:
            raise ValueError("zero_window_s is only used with zero = 'window'")
        return self

    @property
    def factor(self) -> float:
        """The raw value's unit to SI (fraction, m or V)."""
        return OUTPUT_UNITS[self.quantity][self.unit]


class CurrentSpec(ChannelSpec):
    """`[current]`: a logged wire current."""

    unit: Literal["A", "mA"] = Field("A", description="A or mA.")


class VoltageSpec(ChannelSpec):
    """`[voltage]`: a logged voltage across the wire."""

    unit: Literal["V", "mV"] = Field("V", description="V or mV.")


class SupplySpec(ChannelSpec):
    """`[supply]`: the logged supply voltage a PWM switches (a supply that sags under load)."""

    unit: Literal["V", "mV"] = Field("V", description="V or mV.")


class TemperatureSpec(ChannelSpec):
    """`[temperature]`: a measured wire temperature."""

    unit: Literal["C", "K"] = Field("C", description="C or K.")


_SPECS: dict[str, type[_Table]] = {
    "time": TimeSpec,
    "input": InputSpec,
    "output": OutputSpec,
    "current": CurrentSpec,
    "voltage": VoltageSpec,
    "temperature": TemperatureSpec,
    "supply": SupplySpec,
}
#: SI factor of each optional measured channel's unit.
MEASURED_FACTORS: dict[str, dict[str, float]] = {
    "current": CURRENT_UNITS,
    "voltage": VOLTAGE_UNITS,
    "supply": VOLTAGE_UNITS,
}


class _Channels(_Table):
    """The channel tables a mapping or a record may have (checked after the merge)."""

    time: dict[str, Any] | None = None
    input: dict[str, Any] | None = None
    output: dict[str, Any] | None = None
    current: dict[str, Any] | None = None
    voltage: dict[str, Any] | None = None
    temperature: dict[str, Any] | None = None
    supply: dict[str, Any] | None = None


class _RecordTable(_Channels):
    """`[[record]]`: one record to import (its channel tables are checked after the merge)."""

    name: String = Field(description="The record's name (file name of its log).")
    file: FilePath | None = Field(
        None, description="The recording (default: the mapping's `file`)."
    )
    format: Format | None = Field(None, description="csv | tsv | mat | parquet | mcap.")
    held_out: Boolean = Field(False, description="Keep this record out of fitting.")
    window_s: list[Number] | None = Field(
        None,
        min_length=2,
        max_length=2,
        description="[start, end]: only this span, in seconds on the record's clock.",
    )
    group: String | None = Field(None, description="MAT: the struct (or HDF5 group) it is in.")
    delimiter: String | None = Field(None, min_length=1, max_length=1, description="CSV/TSV.")
    skip_rows: Integer | None = Field(
        None, ge=0, le=1000, description="CSV/TSV: rows after the header to skip (a units row)."
    )
    encoding: Encoding | None = Field(None, description="CSV/TSV: the text encoding (utf-8).")
    description: String | None = Field(None, max_length=1000, description="Free text.")


class _MappingTable(_Channels):
    """The mapping file's top level."""

    period_s: Number = Field(0.03, gt=0.0, le=1.0, description="The control period, s.")
    actuator: String = Field("wire", description="The actuator's name in the logs.")
    out: FilePath | None = Field(None, description="Output folder (default: imported/).")
    file: FilePath | None = Field(None, description="The recording every record reads by default.")
    format: Format | None = Field(None, description="Default format of the records' files.")
    delimiter: String | None = Field(None, min_length=1, max_length=1)
    skip_rows: Integer | None = Field(None, ge=0, le=1000)
    encoding: Encoding | None = None
    record: list[Any] = Field(default_factory=list)


@dataclass(frozen=True)
class RecordPlan:
    """One record as the mapping defines it, its channel tables merged and checked."""

    index: int
    name: str
    file: Path
    format: str
    held_out: bool
    window_s: tuple[float, float] | None
    group: str | None
    delimiter: str
    skip_rows: int
    encoding: str
    description: str | None
    time: TimeSpec
    input: InputSpec
    output: OutputSpec
    current: CurrentSpec | None
    voltage: VoltageSpec | None
    temperature: TemperatureSpec | None
    supply: SupplySpec | None

    def channels(self) -> dict[str, ChannelSpec]:
        """The value channels it reads (input, output and the optional ones it maps)."""
        out: dict[str, ChannelSpec] = {"input": self.input, "output": self.output}
        for name in ("current", "voltage", "temperature", "supply"):
            spec = getattr(self, name)
            if spec is not None:
                out[name] = spec
        return out

    def file_of(self, spec: ChannelSpec) -> Path:
        """The file a channel is read from."""
        return spec.file if spec.file is not None else self.file

    def resolved(self) -> dict[str, Any]:
        """The record's merged mapping as plain values (for the log's attachment)."""
        out: dict[str, Any] = {
            "name": self.name,
            "file": str(self.file),
            "format": self.format,
            "held_out": self.held_out,
            "window_s": list(self.window_s) if self.window_s else None,
            "group": self.group,
            "description": self.description,
            "time": self.time.model_dump(mode="json"),
        }
        for name, spec in self.channels().items():
            out[name] = spec.model_dump(mode="json")
        return out


@dataclass(frozen=True)
class MappingPlan:
    """A whole mapping file, checked: the period, actuator, output folder and its records."""

    path: Path
    text: str
    period_s: float
    actuator: str
    out: Path
    records: tuple[RecordPlan, ...]


def _format_of(path: Path) -> str | None:
    name = path.name.lower()
    for ext in sorted(EXTENSIONS, key=len, reverse=True):
        if name.endswith(ext):
            return EXTENSIONS[ext]
    return None


def _anchor(path: Path | None, base: Path) -> Path | None:
    if path is None:
        return None
    return path if path.is_absolute() else base / path


def _validate(
    model: type[_Table], raw: Any, key: str, problems: list[Problem], name: str | None = None
) -> Any:
    if not isinstance(raw, Mapping):
        problems.append(Problem(key, raw, f"must be a table ([{key}])"))
        return None
    try:
        return model.model_validate(raw)
    except ValidationError as err:
        problems.extend(from_validation(err, key, model, name))
        return None


def _merged_channel(
    channel: str,
    top: Mapping[str, Any] | None,
    own: Mapping[str, Any] | None,
    prefix: str,
    problems: list[Problem],
    name: str,
) -> Any:
    """One channel table of a record: the mapping's, overridden key by key by the record's; a
    problem is keyed where its key was set (`output.unit` or `record[1].output.unit`)."""
    if top is None and own is None:
        return None
    merged = {**(top or {}), **(own or {})}
    model = _SPECS[channel]
    try:
        return model.model_validate(merged)
    except ValidationError as err:
        for p in from_validation(err, channel, model):
            sub = p.key.removeprefix(channel).lstrip(".")
            first = re.split(r"[.\[]", sub, maxsplit=1)[0] if sub else ""
            value = p.value if first else MISSING  # a check across keys: the table is named
            if first and own and first in own:
                from_top = False
            elif first and top is not None and first in top:
                from_top = True
            else:  # a missing key or a check across keys: the record's if it overrides any
                from_top = not own
            if from_top:
                problems.append(Problem(p.key, value, p.reason))
            else:
                reason = f"{p.reason} (record {name!r})"
                problems.append(Problem(f"{prefix}.{p.key}", value, reason))
        return None


def _record(
    i: int, raw: Any, top: _MappingTable, base: Path, problems: list[Problem]
) -> RecordPlan | None:
    prefix = f"record[{i}]"
    name = raw.get("name") if isinstance(raw, Mapping) else None
    rec = _validate(_RecordTable, raw, prefix, problems, name if isinstance(name, str) else None)
    if rec is None:
        return None
    before = len(problems)
    if not NAME_RE.match(rec.name):
        problems.append(
            Problem(f"{prefix}.name", rec.name, "must be 1-64 letters, digits, '_' or '-'")
        )
    file = _anchor(rec.file or top.file, base)
    if file is None:
        problems.append(Problem(f"{prefix}.file", MISSING, "required key is missing (or `file`)"))
    fmt = rec.format or top.format or (_format_of(file) if file else None)
    if file is not None and fmt is None:
        problems.append(
            Problem(
                f"{prefix}.format",
                MISSING,
                f"cannot tell the format of {file.name} from its name: set format to one of "
                f"{', '.join(FORMATS)}",
            )
        )
    if rec.window_s is not None and not rec.window_s[0] < rec.window_s[1]:
        problems.append(Problem(f"{prefix}.window_s", rec.window_s, "the start must be first"))
    specs = {
        ch: _merged_channel(ch, getattr(top, ch), getattr(rec, ch), prefix, problems, rec.name)
        for ch in CHANNELS
    }
    for ch in ("input", "output"):
        if getattr(top, ch) is None and getattr(rec, ch) is None:
            problems.append(Problem(f"{prefix}.{ch}", MISSING, f"no [{ch}] and no [{prefix}.{ch}]"))
    supply, inp = specs["supply"], specs["input"]
    if supply is not None and isinstance(inp, InputSpec) and inp.kind != "pwm":
        problems.append(
            Problem(
                f"{prefix}.supply", supply.column, f"a supply is for a pwm input, not {inp.kind}"
            )
        )
    if len(problems) > before or file is None or fmt is None:
        return None
    time = specs["time"] or TimeSpec()
    problems += _placement_problems(prefix, fmt, rec, time, specs)
    if len(problems) > before:
        return None
    delimiter = rec.delimiter or top.delimiter or ("\t" if fmt == "tsv" else ",")
    for ch, spec in specs.items():
        if isinstance(spec, ChannelSpec) and spec.file is not None:
            specs[ch] = spec.model_copy(update={"file": _anchor(spec.file, base)})
    return RecordPlan(
        index=i,
        name=rec.name,
        file=file,
        format=fmt,
        held_out=rec.held_out,
        window_s=(rec.window_s[0], rec.window_s[1]) if rec.window_s else None,
        group=rec.group,
        delimiter=delimiter,
        skip_rows=rec.skip_rows if rec.skip_rows is not None else (top.skip_rows or 0),
        encoding=rec.encoding or top.encoding or "utf-8",
        description=rec.description,
        time=time,
        **{ch: specs[ch] for ch in CHANNELS if ch != "time"},
    )


def _placement_problems(
    prefix: str, fmt: str, rec: _RecordTable, time: TimeSpec, specs: Mapping[str, Any]
) -> list[Problem]:
    """What the format needs of each channel: a column (CSV, TSV, MAT, Parquet) or a topic and
    field (MCAP), a time column unless MCAP; `group` only for MAT, `delimiter` only for text."""
    out: list[Problem] = []
    if rec.group is not None and fmt != "mat":
        out.append(Problem(f"{prefix}.group", rec.group, f"only for MAT files, not {fmt}"))
    for key in ("delimiter", "skip_rows", "encoding"):
        if getattr(rec, key) is not None and fmt not in ("csv", "tsv"):
            out.append(
                Problem(f"{prefix}.{key}", getattr(rec, key), f"only for CSV/TSV, not {fmt}")
            )
    if fmt == "mcap" and time.column is not None:
        out.append(
            Problem(
                f"{prefix}.time.column",
                time.column,
                "an MCAP channel's time is its message's log time or its own `time` field",
            )
        )
    for ch, spec in specs.items():
        if ch == "time" or spec is None:
            continue
        key = f"{prefix}.{ch}"
        if fmt == "mcap":
            for k in ("topic", "field"):
                if getattr(spec, k) is None:
                    out.append(Problem(f"{key}.{k}", MISSING, "required for an MCAP recording"))
            if spec.column is not None:
                out.append(Problem(f"{key}.column", spec.column, "MCAP: use topic and field"))
        else:
            if spec.column is None:
                out.append(Problem(f"{key}.column", MISSING, f"required for a {fmt} recording"))
            for k in ("topic", "field"):
                if getattr(spec, k) is not None:
                    out.append(Problem(f"{key}.{k}", getattr(spec, k), "only for MCAP"))
            if spec.time is None and time.column is None:
                out.append(
                    Problem(f"{key}.time", MISSING, "no time column: set [time] column or this")
                )
    return out


def validate_mapping(data: Mapping[str, Any], path: Path, text: str = "") -> MappingPlan:
    """A parsed mapping (a dict as TOML gives it) checked into a `MappingPlan`; `ConfigError`
    with every problem. Relative paths are relative to `path`'s folder."""
    base = path.resolve().parent
    problems: list[Problem] = []
    allowed = _MappingTable.model_fields
    for key, value in data.items():  # reported here, so the rest is still checked
        if key not in allowed:
            problems.append(Problem(key, value, f"unknown key (allowed: {', '.join(allowed)})"))
    known = {k: v for k, v in data.items() if k in allowed}
    top = _validate(_MappingTable, known, "", problems)
    if top is None:
        raise ConfigError(problems, path)
    if not NAME_RE.match(top.actuator):
        problems.append(
            Problem("actuator", top.actuator, "must be 1-64 letters, digits, '_' or '-'")
        )
    if not top.record:
        problems.append(Problem("record", MISSING, "at least one [[record]] is required"))
    records = [r for i, raw in enumerate(top.record) if (r := _record(i, raw, top, base, problems))]
    seen: dict[str, int] = {}
    for i, raw in enumerate(top.record):
        name = raw.get("name") if isinstance(raw, Mapping) else None
        if not isinstance(name, str):
            continue
        if name in seen:
            other = f"also the name of record[{seen[name]}]"
            problems.append(Problem(f"record[{i}].name", name, other))
        seen.setdefault(name, i)
    if problems:
        raise ConfigError(list({str(p): p for p in problems}.values()), path)
    out = _anchor(top.out, base) or base / "imported"
    return MappingPlan(path, text, top.period_s, top.actuator, out, tuple(records))


def load_mapping(path: str | os.PathLike[str]) -> MappingPlan:
    """Read and check a mapping file; `ConfigError` with every problem in it."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError([Problem("<file>", str(p), f"cannot read: {err}")], p) from err
    return validate_mapping(parse_toml(text, p), p, text)


def time_factor(time: TimeSpec, spec: ChannelSpec) -> float:
    """A channel's time column's unit to seconds (its own `time_unit`, else `[time]`'s)."""
    return TIME_UNITS[spec.time_unit or time.unit]


def temperature_offset(spec: TemperatureSpec) -> float:
    """What is added to a logged temperature to make it Celsius."""
    return TEMPERATURE_OFFSETS[spec.unit]
