"""One record of a mapping, from its files to the per-period values smactl logs
(`ImportedRecord`): the channels read (each file once), their times in seconds on the record's
clock (unit, clock offset), their values in SI units, the output made a strain and re-zeroed,
everything brought onto the control period (`resample`).

The period k of a record starts at `t0 + k ts`, where `t0` is where both the input and the
output have begun (or the record's window starts). Per period:

- `input`: the command applied from `t_k` to `t_k + ts`, its held value averaged over that
  span (what a PWM duty, a voltage or a current delivered in the period; the next period's
  sample sees its effect), and `input_applied`, the same over the period before `t_k`;
- `strain`: the output interpolated at `t_k`, converted, re-zeroed; `valid` where it is known;
- `current_a`, `voltage_v`: logged channels averaged over the period before `t_k` (what flowed
  up to the sample), `resistance_ohm` = V/I of those; `temperature_c` interpolated at `t_k`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smactl.importing.errors import ImportDataError
from smactl.importing.mapping import (
    MEASURED_FACTORS,
    ChannelSpec,
    InputSpec,
    OutputSpec,
    RecordPlan,
    temperature_offset,
    time_factor,
)
from smactl.importing.resample import Series, interpolate, period_average
from smactl.importing.sources import (
    Column,
    FieldRequest,
    Samples,
    TextFormat,
    paired,
    read_delimited,
    read_mat,
    read_mcap,
    read_parquet,
)
from smactl.importing.units import INPUT_SI_UNIT, INPUT_UNITS

#: Fewest periods a record may have.
MIN_PERIODS = 2
#: Most periods a record may have (about 17 days at 30 ms), and most per output sample: more
#: is a time unit read wrongly (milliseconds as seconds), not a recording.
MAX_PERIODS = 50_000_000
PERIODS_PER_OUTPUT_SAMPLE = 20


@dataclass(frozen=True)
class SourceFile:
    """A file a record read: its path, size and SHA-256."""

    path: Path
    size: int
    sha256: str

    @staticmethod
    def of(path: Path) -> SourceFile:
        """The file's size and hash."""
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        return SourceFile(path, path.stat().st_size, h.hexdigest())


@dataclass
class ImportedRecord:
    """A record on the control period (module doc), ready to be logged. `strain_map` is
    `(a, b)` with strain = a * output_raw + b (the output in the sensor's own unit), so the
    sensor's unit can be had back from a strain."""

    plan: RecordPlan
    period_s: float
    t0: float
    t: np.ndarray
    input: np.ndarray
    input_applied: np.ndarray
    strain: np.ndarray
    output_raw: np.ndarray
    current_a: np.ndarray | None
    voltage_v: np.ndarray | None
    resistance_ohm: np.ndarray | None
    temperature_c: np.ndarray | None
    strain_map: tuple[float, float]
    zero_reference: float | None
    sources: list[SourceFile] = field(default_factory=list)
    rates_hz: dict[str, float] = field(default_factory=dict)
    #: A logged PWM supply, V, averaged over the period from `t_k` (as `input`).
    supply_v: np.ndarray | None = None

    @property
    def valid(self) -> np.ndarray:
        """The periods with a known strain."""
        return np.asarray(np.isfinite(self.strain), dtype=bool)

    @property
    def input_kind(self) -> str:
        """current | voltage | duty | power."""
        return self.plan.input.kind

    @property
    def input_unit(self) -> str:
        """The unit the log's `input` is in (A, V, duty: a fraction 0-1, W), the core's names."""
        return INPUT_SI_UNIT[self.plan.input.kind]

    def invalid_spans(self) -> list[tuple[float, float]]:
        """(first, last) log time of each run of periods without a strain."""
        bad = ~self.valid
        out: list[tuple[float, float]] = []
        k = 0
        n = bad.size
        while k < n:
            if bad[k]:
                j = k
                while j + 1 < n and bad[j + 1]:
                    j += 1
                out.append((float(self.t[k]), float(self.t[j])))
                k = j + 1
            else:
                k += 1
        return out

    def summary(self) -> dict[str, Any]:
        """Counts and spans for the attachment and the command's table."""
        finite_in = np.isfinite(self.input)
        return {
            "periods": int(self.t.size),
            "duration_s": float(self.t.size * self.period_s),
            "valid": int(np.count_nonzero(self.valid)),
            "input_missing": int(np.count_nonzero(~finite_in)),
            "input_min": float(np.nanmin(self.input)) if finite_in.any() else None,
            "input_max": float(np.nanmax(self.input)) if finite_in.any() else None,
            "strain_min": float(np.nanmin(self.strain)) if self.valid.any() else None,
            "strain_max": float(np.nanmax(self.strain)) if self.valid.any() else None,
            "invalid_spans_s": [list(s) for s in self.invalid_spans()],
            "rates_hz": self.rates_hz,
        }


def _name_of(spec: ChannelSpec) -> str:
    return spec.column or f"{spec.topic}:{spec.field}"


def _read_file(
    plan: RecordPlan, path: Path, specs: dict[str, ChannelSpec], progress: bool
) -> dict[str, Samples]:
    """The channels `specs` that live in `path`, each as samples in file units."""
    if not path.exists():
        what = ", ".join(f"{ch} ({_name_of(s)})" for ch, s in specs.items())
        raise ImportDataError(f"{path}: no such file (record {plan.name!r}: {what})")
    if plan.format == "mcap":
        requests = {ch: FieldRequest(str(s.topic), str(s.field), s.time) for ch, s in specs.items()}
        return read_mcap(path, requests, progress)
    times = {ch: s.time or plan.time.column for ch, s in specs.items()}
    values = [str(s.column) for s in specs.values()]
    names = list(dict.fromkeys([*values, *map(str, times.values())]))
    stamps: set[str] = set()
    cols: dict[str, Column]
    if plan.format in ("csv", "tsv"):
        text = TextFormat(plan.delimiter, plan.skip_rows, plan.encoding)
        cols = read_delimited(path, names, text, progress)
    elif plan.format == "mat":
        cols = read_mat(path, names, plan.group)
    else:
        cols, stamps = read_parquet(path, names)
    out = {}
    for ch, s in specs.items():
        tname = str(times[ch])
        samples = paired(path, cols[tname], cols[str(s.column)], tname, str(s.column))
        out[ch] = Samples(samples.t, samples.v, samples.where, seconds=tname in stamps)
    return out


def _series(plan: RecordPlan, ch: str, spec: ChannelSpec, raw: Samples) -> Series:
    """A channel's samples on the record's clock: seconds, clock offset, strictly increasing."""
    t = raw.t if raw.seconds else raw.t * time_factor(plan.time, spec)
    t = t + spec.clock_offset_s
    if t.size < 2:
        raise ImportDataError(f"{raw.where}: {t.size} sample(s); the {ch} needs at least 2")
    dt = np.diff(t)
    if not np.all(dt > 0):
        i = int(np.argmax(~(dt > 0)))
        raise ImportDataError(
            f"{raw.where}: time does not increase at sample {i + 1} ({t[i]:.9g} s then "
            f"{t[i + 1]:.9g} s); time stamps must increase strictly"
        )
    return Series.of(t, raw.v, spec.max_gap_s)


def _input_values(plan: RecordPlan, s: Series, where: str) -> Series:
    spec: InputSpec = plan.input
    v = s.v * INPUT_UNITS[spec.kind][spec.unit]
    finite = v[np.isfinite(v)]
    if spec.kind == "pwm" and finite.size and (finite.min() < 0.0 or finite.max() > 1.0):
        raise ImportDataError(
            f"{where}: a duty of {finite.min():.6g} .. {finite.max():.6g} after unit "
            f"{spec.unit!r}: expected 0 .. 1 (is the unit '%'?)"
        )
    if spec.kind in ("current", "power") and finite.size and finite.min() < 0.0:
        raise ImportDataError(f"{where}: a negative {spec.kind} ({finite.min():.6g})")
    return Series(s.t, v, s.max_gap)


def strain_map(spec: OutputSpec) -> tuple[float, float]:
    """(a, b) with strain = a * x + b for the output `x` in its own unit (before re-zeroing):
    `sign * (scale * factor * x + offset_m) / gauge_length_m`, or `sign * factor * x`."""
    if spec.quantity == "strain":
        return spec.sign * spec.factor, 0.0
    scale = 1.0 if spec.scale is None else spec.scale
    length = float(spec.gauge_length_m or 1.0)
    return spec.sign * scale * spec.factor / length, spec.sign * spec.offset_m / length


def _rezero(plan: RecordPlan, t: np.ndarray, strain: np.ndarray) -> float | None:
    """The strain re-zeroing subtracts (None: no re-zeroing), refused if nothing to take it
    from."""
    spec = plan.output
    ok = np.isfinite(strain)
    if spec.zero == "none":
        return None
    if spec.zero == "first":
        if not ok.any():
            raise ImportDataError(f"record {plan.name!r}: no valid output to re-zero on")
        return float(strain[np.argmax(ok)])
    assert spec.zero_window_s is not None
    a, b = spec.zero_window_s
    sel = ok & (t >= a) & (t <= b)
    if not sel.any():
        raise ImportDataError(
            f"record {plan.name!r}: output.zero_window_s = [{a}, {b}] s holds no valid output "
            f"(the record spans 0 .. {t[-1]:.6g} s since its start)"
        )
    return float(np.mean(strain[sel]))


def _span(name: str, s: Series, end: float) -> str:
    return f"{name} {s.t[0]:.6g} .. {end:.6g} s"


def build_record(
    plan: RecordPlan, period_s: float, progress: bool = False, note: Callable[[str], None] = print
) -> ImportedRecord:
    """Read a record's files and bring it onto the period (module doc). `note` is told what
    is being read."""
    channels = plan.channels()
    by_file: dict[Path, dict[str, ChannelSpec]] = {}
    for ch, spec in channels.items():
        by_file.setdefault(plan.file_of(spec), {})[ch] = spec
    raw: dict[str, Samples] = {}
    for path, specs in by_file.items():
        note(f"{plan.name}: reading {path.name} ({', '.join(specs)})")
        try:
            raw.update(_read_file(plan, path, specs, progress))
        except OSError as e:  # unreadable: permissions, a folder, a vanished file
            raise ImportDataError(f"{path}: cannot read: {e.strerror or e}") from e
    series = {ch: _series(plan, ch, channels[ch], raw[ch]) for ch in channels}
    series["input"] = _input_values(plan, series["input"], raw["input"].where)
    inp, out = series["input"], series["output"]
    start = max(inp.t[0], out.t[0])
    stop_in, stop_out = inp.end, float(out.t[-1])
    if plan.window_s is not None:
        start = max(start, plan.window_s[0])
        stop_in = min(stop_in, plan.window_s[1])
        stop_out = min(stop_out, plan.window_s[1])
    ts = period_s
    n = int(np.floor(min((stop_in - start) / ts, (stop_out - start) / ts + 1) + 1e-9))
    if n < MIN_PERIODS:
        window = f"; window_s {list(plan.window_s)}" if plan.window_s else ""
        raise ImportDataError(
            f"record {plan.name!r}: the input and the output overlap for less than "
            f"{MIN_PERIODS} periods of {ts} s ({_span('input', inp, inp.end)}, "
            f"{_span('output', out, float(out.t[-1]))}{window}): check time units and "
            "clock_offset_s"
        )
    if n > MAX_PERIODS or n > PERIODS_PER_OUTPUT_SAMPLE * out.t.size:
        raise ImportDataError(
            f"record {plan.name!r}: {n} periods of {ts} s from {out.t.size} output samples "
            f"({_span('output', out, float(out.t[-1]))}): are the time units right? (time "
            f"unit {plan.output.time_unit or plan.time.unit!r})"
        )
    tk = start + ts * np.arange(n)
    a, b = strain_map(plan.output)
    output_raw = interpolate(out, tk)
    strain = a * output_raw + b
    t_log = ts * np.arange(n)
    ref = _rezero(plan, t_log, strain)
    if ref is not None:
        strain = strain - ref + plan.output.zero_strain
    measured: dict[str, np.ndarray] = {}
    for ch in ("current", "voltage"):
        if ch in series:
            unit = getattr(plan, ch).unit
            measured[ch] = period_average(series[ch], tk - ts, ts) * MEASURED_FACTORS[ch][unit]
    resistance = None
    if "current" in measured and "voltage" in measured:
        i, v = measured["current"], measured["voltage"]
        with np.errstate(invalid="ignore", divide="ignore"):
            resistance = np.where(np.abs(i) > 1e-9, v / i, np.nan)
    supply = None
    if plan.supply is not None:
        supply = (
            period_average(series["supply"], tk, ts) * MEASURED_FACTORS["supply"][plan.supply.unit]
        )
    temperature = None
    if plan.temperature is not None:
        temperature = interpolate(series["temperature"], tk) + temperature_offset(plan.temperature)
    rates = {ch: (1.0 / s.step if s.step > 0 else 0.0) for ch, s in series.items()}
    return ImportedRecord(
        plan=plan,
        period_s=ts,
        t0=float(start),
        t=t_log,
        input=period_average(inp, tk, ts),
        input_applied=period_average(inp, tk - ts, ts),
        strain=strain,
        output_raw=output_raw,
        current_a=measured.get("current"),
        voltage_v=measured.get("voltage"),
        resistance_ohm=resistance,
        temperature_c=temperature,
        supply_v=supply,
        strain_map=(a, b if ref is None else b - ref + plan.output.zero_strain),
        zero_reference=ref,
        sources=[SourceFile.of(p) for p in by_file],
        rates_hz=rates,
    )
