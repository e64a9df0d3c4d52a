"""`smactl import`: recordings in every format brought in through a mapping file and written as
smactl logs, read back with the `mcap` library, every message valid under its JSON schema; the
bench fixtures (tests/data/bench) against the plant that made them; units, position to strain,
re-zeroing, clock offsets, gaps; and the errors a user gets for a bad mapping or file."""

from __future__ import annotations

import gzip
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from smactl.cli import main
from smactl.config import ConfigError
from smactl.importing import STATE_SCHEMA, ImportDataError, import_mapping, load_mapping
from smactl.mcaplog import decode_message, validate_log, validate_message
from smactl.runlog import RunData

BENCH = Path(__file__).resolve().parent / "data" / "bench"
sys.path.insert(0, str(BENCH))
import make_bench_fixtures as fixtures  # noqa: E402

TS = 0.03


def _mcap(path: Path) -> tuple[dict, dict[str, bytes], list[tuple[str, dict]]]:
    """(run metadata, attachments, (topic, message) in order) through the mcap library."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name: bytes(a.data) for a in reader.iter_attachments()}
        msgs = [
            (ch.topic, decode_message(m.data))
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
    return meta["run"], atts, msgs


def _valid_log(path: Path) -> list[tuple[str, dict]]:
    """Every message valid under its schema, the state ones under the import's; the messages."""
    _, _, msgs = _mcap(path)
    assert validate_log(path) == len(msgs)
    for topic, msg in msgs:
        if topic.endswith("/state"):
            validate_message(topic, msg, STATE_SCHEMA)
            validate_message(topic, msg)  # and under the record's own state schema
        else:
            validate_message(topic, msg)
    return msgs


def _column(msgs: list[tuple[str, dict]], key: str) -> np.ndarray:
    return np.array(
        [m.get(key, math.nan) for t, m in msgs if t.endswith("/state")], dtype=np.float64
    )


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _csv(path: Path, header: list[str], *cols: np.ndarray) -> Path:
    rows = [",".join(header)]
    for row in zip(*cols, strict=True):
        rows.append(",".join("" if v is None else repr(float(v)) for v in row))
    return _write(path, "\n".join(rows) + "\n")


MAPPING = """\
period_s = 0.03
[time]
column = "t"
[input]
column = "u"
kind = "pwm"
unit = "fraction"
supply_v = 12.0
[output]
column = "y"
quantity = "strain"
unit = "fraction"
[[record]]
name = "r"
file = "{file}"
"""


def _simple(tmp_path: Path, n: int = 1000, dt: float = 1e-3) -> tuple[Path, np.ndarray]:
    t = np.arange(n) * dt
    u = 0.1 + 0.05 * np.sin(2 * np.pi * t)
    y = 0.04 - 0.01 * np.sin(2 * np.pi * (t - 0.1))
    return _csv(tmp_path / "rec.csv", ["t", "u", "y"], t, u, y), t


def _import(mapping: Path, out: Path) -> list[tuple[str, dict]]:
    (res,) = import_mapping(mapping, out)
    return _valid_log(res.path)


# -- the bench fixtures ------------------------------------------------------------------


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Both fixture mappings imported through the command line."""
    out = tmp_path_factory.mktemp("bench")
    for name in ("csv", "mat"):
        assert main(["import", str(BENCH / f"bench_{name}.toml"), "--out", str(out / name)]) == 0
    return {"csv": out / "csv", "mat": out / "mat"}


@pytest.fixture(scope="module")
def truth() -> dict[str, fixtures.Recording]:
    return {r.name: r for r in fixtures.recordings()}


def test_the_fixtures_csv_and_mat_import_into_valid_logs_with_the_same_numbers(bench):
    for name, (_, held_out) in fixtures.RECORDS.items():
        logs = {fmt: bench[fmt] / f"{name}.mcap" for fmt in bench}
        msgs = {fmt: _valid_log(p) for fmt, p in logs.items()}
        for key in ("strain", "input", "input_applied", "output_raw", "k"):
            a, b = (_column(msgs[f], key) for f in ("csv", "mat"))
            # The CSV has the driver's times to the millisecond, the MAT file as computed.
            assert np.allclose(a, b, equal_nan=True, rtol=0, atol=1e-9), (name, key)
        run, atts, _ = _mcap(logs["csv"])
        assert run["backend"] == "import" and run["experiment"] == "import"
        assert run["record"] == name and run["held_out"] == str(held_out).lower()
        assert (run["input_kind"], run["input_unit"], run["supply_v"]) == (
            "pwm",
            "duty",
            "6.0",
        )
        doc = json.loads(atts["import.json"])
        assert doc["format"] == "smactl-import" and doc["mapping"]["name"] == name
        assert atts["mapping.toml"] == (BENCH / "bench_csv.toml").read_bytes()
        assert [Path(s["path"]).name for s in doc["sources"]] == [
            f"{name}_duty.csv",
            f"{name}_position.csv",
        ]


def test_no_duty_is_written_as_a_current(bench):
    msgs = _valid_log(bench["csv"] / "major_loop.mcap")
    states = [m for t, m in msgs if t.endswith("/state")]
    for key in ("current_a", "open_loop_a", "command_a", "applied_a"):
        assert all(key not in m for m in states), key
    assert max(m["input"] for m in states) == pytest.approx(fixtures.DUTY_MAX)


def test_the_imported_input_is_the_1_khz_duty_averaged_over_each_period(bench, truth):
    rec = truth["random_duty"]
    doc = json.loads(_mcap(bench["csv"] / "random_duty.mcap")[1]["import.json"])
    t0 = doc["source_t0_s"]
    got = _column(_valid_log(bench["csv"] / "random_duty.mcap"), "input")
    k0 = round(t0 / fixtures.DUTY_DT_S)
    per = round(TS / fixtures.DUTY_DT_S)
    want = rec.duty[k0 : k0 + per * got.size].reshape(got.size, per).mean(axis=1)
    assert np.max(np.abs(got - want)) < 1e-12


def test_the_imported_strain_is_the_plants_within_the_sensors_noise(bench, truth):
    """Position (mm, its own clock, offset, sign, drift) to strain, re-zeroed: against the
    plant's true strain at the period's time, once the sensor's drift is taken out, the
    residual is the sensor's noise; without the clock offset it would not be."""
    for name, rec in truth.items():
        msgs = _valid_log(bench["csv"] / f"{name}.mcap")
        doc = json.loads(_mcap(bench["csv"] / f"{name}.mcap")[1]["import.json"])
        t = doc["source_t0_s"] + _column(msgs, "t")
        strain = _column(msgs, "strain")
        ok = np.isfinite(strain)
        true = np.interp(t, rec.t_true, rec.strain_true)
        drift = np.interp(t, rec.t_true, rec.drift_m) / fixtures.LENGTH_M
        resid = (strain + drift - true)[ok]
        noise = fixtures.POSITION_NOISE_M / fixtures.LENGTH_M
        assert np.std(resid) < 3 * noise, name
        # Re-zeroed to the cold wire's strain: the first sample is 0.0447.
        assert strain[np.argmax(ok)] == pytest.approx(0.0447, abs=1e-12)
        # The clock offset matters: on the driver's clock without it, the motion is 0.137 s late.
        late = np.interp(t - fixtures.POSITION_CLOCK_LAG_S, rec.t_true, rec.strain_true)
        if name in ("major_loop", "step_3"):
            assert np.std((strain + drift - late)[ok]) > 10 * np.std(resid)


def test_the_sensor_dropout_is_marked_invalid_not_interpolated(bench, truth):
    msgs = _valid_log(bench["csv"] / "step_2.mcap")
    t, strain = _column(msgs, "t"), _column(msgs, "strain")
    valid = np.array([m["valid"] for tp, m in msgs if tp.endswith("/state")])
    assert np.array_equal(valid, np.isfinite(strain))
    bad = t[~valid]
    # The sensor's dropout: 5.0-5.2 s on the driver's clock (1 period of margin each side).
    doc = json.loads(_mcap(bench["csv"] / "step_2.mcap")[1]["import.json"])
    assert 5 <= bad.size <= 9
    assert bad.min() + doc["source_t0_s"] >= 5.0 - 2 * TS
    assert bad.max() + doc["source_t0_s"] <= 5.2 + TS
    gaps = [m for tp, m in msgs if tp == "/events"]
    assert len(gaps) == 1 and gaps[0]["code"] == "import_gap"
    assert "position_mm" in gaps[0]["message"]


def test_the_runlog_reader_reads_an_imported_log(bench):
    run = RunData.from_mcap(bench["mat"] / "random_duty.mcap")
    assert run.recovered.complete and run.experiment == "import"
    a = run.actuator("wire")
    assert len(a) == 533
    assert np.all(np.isnan(a.state["current_a"]))  # no current was logged
    assert np.nanmax(a.state["input"]) <= fixtures.DUTY_MAX
    assert run.run_info["held_out"] == "true"


def test_regenerating_the_fixtures_gives_the_same_bytes(tmp_path: Path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    script = BENCH / "make_bench_fixtures.py"
    out = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "5 records" in out.stdout
    made = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert len(made) == 13
    for rel in made:
        if rel.suffix == ".mat":  # compressed by zlib, whose bytes may differ between versions
            from scipy.io import loadmat

            a, b = (loadmat(d / rel, simplify_cells=True) for d in (tmp_path, BENCH))
            for name in fixtures.RECORDS:
                for key, value in a[name].items():
                    assert np.array_equal(value, b[name][key], equal_nan=True), (name, key)
        else:
            assert (tmp_path / rel).read_bytes() == (BENCH / rel).read_bytes(), rel
    committed = sum(
        p.stat().st_size for p in BENCH.rglob("*") if p.is_file() and p.suffix != ".pyc"
    )
    assert committed < 1_000_000


# -- formats ------------------------------------------------------------------------------


def _reference(tmp_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples every format test writes: 1 kHz input, 100 Hz output with a nan and a gap."""
    t = np.arange(2000) * 1e-3
    u = np.round(0.1 + 0.05 * np.sin(2 * np.pi * t), 4)
    ty = np.arange(200) * 0.01
    y = 0.04 - 0.01 * np.sin(2 * np.pi * ty)
    y[50] = np.nan
    keep = (ty < 1.2) | (ty > 1.4)
    return t, u, ty[keep], y[keep]


def _fmt_mapping(tmp_path: Path, file: str, extra: str = "", columns: bool = True) -> Path:
    cols = (
        ('[input]\ncolumn = "u"\ntime = "t"\n', '[output]\ncolumn = "y"\ntime = "ty"\n')
        if columns
        else ("[input]\n", "[output]\n")
    )
    text = f"""\
{extra}
[time]
unit = "s"
{cols[0]}kind = "pwm"
unit = "fraction"
{cols[1]}quantity = "strain"
unit = "fraction"
[[record]]
name = "r"
file = "{file}"
"""
    return _write(tmp_path / "map.toml", text)


def _expected(tmp_path: Path) -> dict[str, np.ndarray]:
    t, u, ty, y = _reference(tmp_path)
    wide = np.full(t.size, np.nan)
    wide[np.searchsorted(t, ty)] = y
    path = tmp_path / "ref.csv"
    rows = ["t,u,ty,y"]
    yi = iter(zip(ty, y, strict=True))
    nxt = next(yi, None)
    for ti, ui in zip(t, u, strict=True):
        if nxt is not None and abs(nxt[0] - ti) < 1e-9:
            rows.append(",".join(repr(float(x)) for x in (ti, ui, nxt[0], nxt[1])))
            nxt = next(yi, None)
        else:
            rows.append(f"{float(ti)!r},{float(ui)!r},,")
    _write(path, "\n".join(rows) + "\n")
    msgs = _import(_fmt_mapping(tmp_path, "ref.csv"), tmp_path / "ref")
    return {k: _column(msgs, k) for k in ("strain", "input", "valid")}


def _same(msgs: list[tuple[str, dict]], want: dict[str, np.ndarray]) -> None:
    for key in ("strain", "input"):
        got = _column(msgs, key)
        assert np.allclose(got, want[key], equal_nan=True, rtol=0, atol=1e-12), key
    assert np.isnan(want["strain"]).sum() >= 6  # the nan and the gap are marked


def test_a_csv_with_a_slower_channel_in_sparse_rows_is_read_as_two_rates(tmp_path: Path):
    want = _expected(tmp_path)
    assert want["input"].size == 66
    _, _, ty, y = _reference(tmp_path)
    strain = want["strain"]
    times = 0.03 * np.arange(strain.size)
    ok = np.isfinite(strain)
    assert np.allclose(strain[ok], np.interp(times[ok], ty, y), atol=1e-12)


def test_tsv_and_gzip_csv_read_as_csv(tmp_path: Path):
    want = _expected(tmp_path)
    text = (tmp_path / "ref.csv").read_text()
    _write(tmp_path / "ref.tsv", text.replace(",", "\t"))
    _same(_import(_fmt_mapping(tmp_path, "ref.tsv"), tmp_path / "tsv"), want)
    (tmp_path / "ref.csv.gz").write_bytes(gzip.compress(text.encode(), mtime=0))
    _same(_import(_fmt_mapping(tmp_path, "ref.csv.gz"), tmp_path / "gz"), want)


def test_a_mat_v5_file(tmp_path: Path):
    from scipy.io import savemat

    want = _expected(tmp_path)
    t, u, ty, y = _reference(tmp_path)
    savemat(tmp_path / "rec.mat", {"t": t, "u": u, "ty": ty, "y": y})
    _same(_import(_fmt_mapping(tmp_path, "rec.mat"), tmp_path / "mat"), want)


def _mat73(path: Path, group: str | None, data: dict[str, np.ndarray]) -> None:
    """A MATLAB v7.3 file as MATLAB writes one: HDF5 after a 512-byte header, every array
    transposed (a column vector is 1xN in HDF5)."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=512) as f:
        where = f.create_group(group) if group else f
        for k, v in data.items():
            where.create_dataset(k, data=(v.reshape(-1, 1) if v.ndim == 1 else v).T)
    raw = bytearray(path.read_bytes())
    raw[:128] = b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116) + b"\x00" * 12
    path.write_bytes(bytes(raw))


@pytest.mark.parametrize("version", ["v5", "v7.3"])
def test_the_columns_of_a_mat_matrix_by_matlab_indexing(tmp_path: Path, version):
    from scipy.io import savemat

    want = _expected(tmp_path)
    t, u, ty, y = _reference(tmp_path)
    data = {"data": np.column_stack([t, np.zeros_like(t), u]), "ty": ty, "y": y}
    if version == "v5":
        savemat(tmp_path / "rec.mat", data)
    else:
        _mat73(tmp_path / "rec.mat", None, data)
    text = _fmt_mapping(tmp_path, "rec.mat").read_text()
    text = text.replace('column = "u"\ntime = "t"', 'column = "data(:,3)"\ntime = "data(:, 1)"')
    _same(_import(_write(tmp_path / "map.toml", text), tmp_path / version), want)
    text = text.replace("data(:,3)", "data(:,4)")
    with pytest.raises(
        ImportDataError, match=r"rec\.mat: data\(:,4\): column 4 of a float64 2000x3"
    ):
        import_mapping(_write(tmp_path / "map.toml", text), tmp_path / "bad")


def test_a_mat_v73_file_through_h5py(tmp_path: Path):
    want = _expected(tmp_path)
    t, u, ty, y = _reference(tmp_path)
    _mat73(tmp_path / "rec.mat", "run1", {"t": t, "u": u, "ty": ty, "y": y})
    mapping = _fmt_mapping(tmp_path, "rec.mat")
    _write(mapping, mapping.read_text() + 'group = "run1"\n')
    _same(_import(mapping, tmp_path / "mat73"), want)


def test_a_parquet_file_with_nulls_for_the_slower_channel(tmp_path: Path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    want = _expected(tmp_path)
    t, u, ty, y = _reference(tmp_path)
    idx = np.searchsorted(t, ty)
    ycol = [None] * t.size
    tycol = [None] * t.size
    for i, tv, yv in zip(idx, ty, y, strict=True):
        ycol[i], tycol[i] = float(yv), float(tv)
    table = pa.table({"t": t, "u": u, "ty": pa.array(tycol), "y": pa.array(ycol)})
    pq.write_table(table, tmp_path / "rec.parquet")
    _same(_import(_fmt_mapping(tmp_path, "rec.parquet"), tmp_path / "pq"), want)
    text = _fmt_mapping(tmp_path, "rec.parquet").read_text().replace('"y"', '"pos"')
    with pytest.raises(
        ImportDataError,
        match=r"rec\.parquet: no column 'pos'; the file holds 4 column\(s\): t \(double\), "
        r"u \(double\), ty \(double\), y \(double\)",
    ):
        import_mapping(_write(tmp_path / "map.toml", text), tmp_path / "bad")


def _foreign_mcap(path: Path) -> None:
    t, u, ty, y = _reference(path.parent)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        cmd = w.register_channel("/driver/cmd", "json", 0)
        pos = w.register_channel("/sensor/pos", "json", 0)
        raw = w.register_channel("/camera/raw", "protobuf", 0)
        w.add_message(raw, log_time=0, publish_time=0, data=b"\x00")
        base = 0  # (epoch times work too, to a few tenths of a microsecond as seconds)
        for ti, ui in zip(t, u, strict=True):
            ns = base + round(ti * 1e9)
            w.add_message(cmd, ns, json.dumps({"pwm": {"duty": ui}}).encode(), ns)
        for ti, yi in zip(ty, y, strict=True):
            ns = base + round(ti * 1e9)
            value = None if math.isnan(yi) else yi
            sec = int(ti // 1)
            ros = {"sec": sec, "nanosec": round((ti - sec) * 1e9)}
            msg = {"stamp": ti, "header": {"stamp": ros}, "values": [0.0, value]}
            w.add_message(pos, ns, json.dumps(msg).encode(), ns)
        w.finish()


def test_a_foreign_mcap_by_topic_and_field(tmp_path: Path):
    want = _expected(tmp_path)
    _foreign_mcap(tmp_path / "other.mcap")
    text = _fmt_mapping(tmp_path, "other.mcap", columns=False).read_text()
    text = text.replace("[input]\n", '[input]\ntopic = "/driver/cmd"\nfield = "pwm.duty"\n')
    text = text.replace(
        "[output]\n", '[output]\ntopic = "/sensor/pos"\nfield = "values[1]"\ntime = "stamp"\n'
    )
    _same(_import(_write(tmp_path / "map.toml", text), tmp_path / "mcap"), want)
    # A ROS time stamp {sec, nanosec} is read as seconds, whatever [time] unit says.
    text = text.replace('time = "stamp"', 'time = "header.stamp"').replace(
        'unit = "s"', 'unit = "ms"'
    )
    _same(_import(_write(tmp_path / "map.toml", text), tmp_path / "ros"), want)


def test_a_missing_optional_reader_names_its_extra(tmp_path: Path, monkeypatch):
    t, u, ty, y = _reference(tmp_path)
    _mat73(tmp_path / "rec.mat", None, {"t": t, "u": u, "ty": ty, "y": y})
    (tmp_path / "rec.parquet").write_bytes(b"PAR1")
    monkeypatch.setitem(sys.modules, "h5py", None)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(ImportDataError, match=r"rec\.mat: .*needs h5py.*smactl\[mat73\]"):
        import_mapping(_fmt_mapping(tmp_path, "rec.mat"), tmp_path / "a")
    with pytest.raises(ImportDataError, match=r"rec\.parquet: .*needs pyarrow.*smactl\[parquet\]"):
        import_mapping(_fmt_mapping(tmp_path, "rec.parquet"), tmp_path / "b")


# -- conversions -------------------------------------------------------------------------


def _conversion_mapping(tmp_path: Path, output: str, top: str = "", record: str = "") -> Path:
    return _write(
        tmp_path / "map.toml",
        f"""\
{top}
[time]
column = "t"
unit = "ms"
[input]
column = "i"
kind = "current"
unit = "mA"
[output]
column = "y"
{output}
[[record]]
name = "r"
file = "rec.csv"
{record}
""",
    )


def test_a_voltage_sensor_to_strain_with_scale_offset_sign_and_gauge_length(tmp_path: Path):
    t_ms = np.arange(0, 3000, 10.0)  # 100 Hz in ms: the periods fall on samples every 30 ms
    volts = 1.0 + 0.5 * np.sin(t_ms / 400)
    i_ma = 300 + 100 * np.sin(t_ms / 300)
    _csv(tmp_path / "rec.csv", ["t", "i", "y"], t_ms, i_ma, volts)
    out = """quantity = "voltage"
unit = "mV"
scale = 2000.0        # mm per V as m per mV... 2 m/V
offset_m = -0.0015
sign = -1
gauge_length_m = 0.5
"""
    out = out.replace("scale = 2000.0        # mm per V as m per mV... 2 m/V", "scale = 2.0")
    msgs = _import(_conversion_mapping(tmp_path, out), tmp_path / "o")
    strain = _column(msgs, "strain")
    k = np.arange(strain.size)
    v_at = volts[3 * k] * 1e-3  # mV -> V
    assert np.allclose(strain, -(2.0 * v_at - 0.0015) / 0.5, rtol=0, atol=1e-15)
    assert np.allclose(_column(msgs, "output_raw"), volts[3 * k], atol=1e-12)
    # A current input is a current: in A, where the record puts a current command.
    states = [m for tp, m in msgs if tp.endswith("/state")]
    assert states[5]["input"] == pytest.approx(states[5]["command_a"])
    assert states[5]["open_loop_a"] == states[5]["command_a"]
    assert states[6]["applied_a"] == pytest.approx(states[5]["command_a"])
    assert 0.2 < states[5]["input"] < 0.4
    assert "current_a" not in states[5]  # not measured: only the command


@pytest.mark.parametrize(
    ("zero", "expect"),
    [
        ('zero = "first"\nzero_strain = 0.04', lambda s: s - s[0] + 0.04),
        ('zero = "window"\nzero_window_s = [0.3, 0.6]', lambda s: s - s[10:21].mean()),
    ],
)
def test_re_zeroing_per_record(tmp_path: Path, zero, expect):
    t_ms = np.arange(0, 3000, 10.0)
    y_mm = 5.0 + 0.2 * np.sin(t_ms / 500)
    _csv(tmp_path / "rec.csv", ["t", "i", "y"], t_ms, np.full(t_ms.size, 100.0), y_mm)
    base = 'quantity = "position"\nunit = "mm"\ngauge_length_m = 0.1\n'
    plain = _column(_import(_conversion_mapping(tmp_path, base), tmp_path / "a"), "strain")
    zeroed = _column(_import(_conversion_mapping(tmp_path, base + zero), tmp_path / "b"), "strain")
    assert np.allclose(plain, y_mm[::3][: plain.size] * 1e-3 / 0.1, atol=1e-15)
    assert np.allclose(zeroed, expect(plain), atol=1e-15)


def test_a_clock_offset_shifts_a_channel_onto_the_records_clock(tmp_path: Path):
    """The output logger's clock is 250 ms behind: with clock_offset_s = 0.25 its samples land
    where the input's are; the input starts the record."""
    t_ms = np.arange(0, 3000, 10.0)
    step = np.where(t_ms >= 1500, 1.0, 0.0)
    y = step * 1e-3
    _csv(tmp_path / "rec.csv", ["t", "i", "y", "ty"], t_ms, 100 * step, y, t_ms - 250.0)
    out = 'time = "ty"\nclock_offset_s = 0.25\nquantity = "strain"\nunit = "fraction"\n'
    msgs = _import(_conversion_mapping(tmp_path, out), tmp_path / "a")
    inp, strain = _column(msgs, "input"), _column(msgs, "strain")
    assert np.flatnonzero(inp > 0)[0] == np.flatnonzero(strain > 0)[0] == 50
    out0 = out.replace("clock_offset_s = 0.25", "clock_offset_s = 0.0")
    msgs0 = _import(_conversion_mapping(tmp_path, out0), tmp_path / "b")
    # On its own clock the step comes 250 ms later; the record starts where both have begun.
    s0 = _column(msgs0, "strain")
    assert np.flatnonzero(s0 > 0)[0] == 42 and np.flatnonzero(_column(msgs0, "input") > 0)[0] == 50


def test_several_records_of_one_file_by_window_and_a_held_out_one(tmp_path: Path):
    path, _ = _simple(tmp_path, n=6000)
    _write(
        tmp_path / "map.toml",
        MAPPING.replace('[[record]]\nname = "r"\nfile = "{file}"\n', "")
        + f"""\
file = "{path.name}"
[[record]]
name = "first"
window_s = [0.0, 2.0]
[[record]]
name = "second"
window_s = [3.0, 5.5]
held_out = true
""",
    )
    with pytest.raises(ConfigError, match=r"record\[0\]\.file"):
        load_mapping(tmp_path / "map.toml")  # `file` after a table belongs to that table
    text = (tmp_path / "map.toml").read_text().replace(f'file = "{path.name}"\n', "")
    _write(tmp_path / "map.toml", f'file = "{path.name}"\n' + text)
    res = import_mapping(tmp_path / "map.toml", tmp_path / "o")
    assert [(r.name, r.held_out, r.summary["periods"]) for r in res] == [
        ("first", False, 66),
        ("second", True, 83),
    ]
    run = RunData.from_mcap(res[1].path)
    assert json.loads(run.attachments["import.json"])["source_t0_s"] == pytest.approx(3.0)


def test_current_voltage_and_temperature_channels(tmp_path: Path):
    t = np.arange(0, 2.0, 1e-3)
    i = np.full(t.size, 0.25)
    v = np.full(t.size, 1.5)
    temp_k = 300.0 + t
    y = np.full(t.size, 0.03)
    _csv(
        tmp_path / "rec.csv",
        ["t", "u", "y", "i", "v", "temp"],
        t,
        np.full(t.size, 0.1),
        y,
        i,
        v,
        temp_k,
    )
    text = MAPPING.format(file="rec.csv") + ""
    text = text.replace(
        "[[record]]",
        '[current]\ncolumn = "i"\n[voltage]\ncolumn = "v"\n[temperature]\ncolumn = "temp"\n'
        'unit = "K"\n[[record]]',
    )
    msgs = _import(_write(tmp_path / "map.toml", text), tmp_path / "o")
    states = [m for tp, m in msgs if tp.endswith("/state")]
    assert "current_a" not in states[0]  # the period before the first sample is not recorded
    s = states[10]
    assert s["current_a"] == pytest.approx(0.25) and s["voltage_v"] == pytest.approx(1.5)
    assert s["resistance_ohm"] == pytest.approx(6.0)
    assert s["temperature_measured_c"] == pytest.approx(300.0 + s["t"] - 273.15)
    assert s["input"] == pytest.approx(0.1)


# -- errors --------------------------------------------------------------------------------


def _cli_error(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    with pytest.raises(SystemExit) as e:
        main(["import", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_a_bad_mapping_lists_every_problem_with_its_key(tmp_path: Path, capsys):
    path, _ = _simple(tmp_path)
    text = MAPPING.format(file=path.name)
    text = text.replace('unit = "fraction"\nsupply_v', 'unit = "mA"\nsupply_v')
    text = text.replace('quantity = "strain"', 'quantity = "strain"\ngauge_length_m = 1.0')
    text = text.replace("period_s = 0.03", "period_s = 0.03\ncolour = 'red'")
    text += (
        '[[record]]\nname = "r"\nfile = "rec.csv"\n[record.output]\nunit = "yards"\nzero = "x"\n'
    )
    err = _cli_error(capsys, str(_write(tmp_path / "map.toml", text)))
    assert "map.toml" in err
    assert "colour = 'red': unknown key" in err
    assert "6 problem(s)" in err
    assert "input.unit = 'mA': not one of the pwm input's units: 'fraction' or '%'" in err
    assert "output: gauge_length_m: only for a position or voltage output" in err
    assert "record[1].output.zero = 'x'" in err
    assert "record[1].output.unit = 'yards': not one of the strain output's units" in err
    assert "record[1].name = 'r': also the name of record[0]" in err


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            ('column = "y"', 'column = "pos"'),
            r"rec\.csv: no column 'pos'; the file holds 3 column\(s\): t, u, y",
        ),
        (
            ("supply_v = 12.0", "supply_v = 12.0\nclock_offset_s = 100.0"),
            r"record 'r': the input and the output overlap for less than 2 periods.*clock_offset_s",
        ),
        (
            ('file = "rec.csv"', 'file = "nothere.csv"'),
            r"nothere\.csv: no such file \(record 'r': input \(u\), output \(y\)\)",
        ),
    ],
)
def test_a_bad_file_is_named_with_what_it_holds(tmp_path: Path, capsys, change, message):
    path, _ = _simple(tmp_path)
    text = MAPPING.format(file=path.name).replace(*change)
    err = _cli_error(capsys, str(_write(tmp_path / "map.toml", text)), "--out", str(tmp_path / "o"))
    assert __import__("re").search(message, err), err


def test_file_errors_name_the_variable_and_list_the_contents(tmp_path: Path):
    from scipy.io import savemat

    savemat(tmp_path / "rec.mat", {"run1": {"t": np.arange(10.0), "u": np.zeros(10)}})
    mapping = _fmt_mapping(tmp_path, "rec.mat")
    with pytest.raises(
        ImportDataError,
        match=r"rec\.mat: no variable 'u'; the file holds 2 variable\(s\): "
        r"run1\.t \(float64 10\), run1\.u \(float64 10\)",
    ):
        import_mapping(mapping, tmp_path / "o")
    _foreign_mcap(tmp_path / "other.mcap")
    text = _fmt_mapping(tmp_path, "other.mcap", columns=False).read_text()
    text = text.replace("[input]\n", '[input]\ntopic = "/driver/cmd"\nfield = "pwm.duty"\n')
    text = text.replace("[output]\n", '[output]\ntopic = "/camera/raw"\nfield = "x"\n')
    with pytest.raises(ImportDataError, match=r"'/camera/raw' is encoded as 'protobuf'"):
        import_mapping(_write(tmp_path / "map.toml", text), tmp_path / "o")
    text = text.replace('"/camera/raw"', '"/cam"')
    with pytest.raises(
        ImportDataError,
        match=r"no topic '/cam'; the file holds 3 topic\(s\): /camera/raw \(protobuf, 1 "
        r"messages\), /driver/cmd \(json, 2000 messages\)",
    ):
        import_mapping(_write(tmp_path / "map.toml", text), tmp_path / "o")
    text = text.replace('topic = "/cam"\nfield = "x"', 'topic = "/sensor/pos"\nfield = "value"')
    with pytest.raises(
        ImportDataError, match=r"no number at 'value'; its messages hold: header, stamp, values"
    ):
        import_mapping(_write(tmp_path / "map.toml", text), tmp_path / "o")


def test_bad_values_in_a_file(tmp_path: Path):
    path, t = _simple(tmp_path)
    mapping = _write(tmp_path / "map.toml", MAPPING.format(file=path.name))
    text = path.read_text().splitlines()
    bad = [*text[:5], text[5].replace(text[5].split(",")[1], "1.2.3"), *text[6:]]
    _write(path, "\n".join(bad) + "\n")
    with pytest.raises(
        ImportDataError, match=r"rec\.csv: row 6, column 'u': '1\.2\.3' is not a number"
    ):
        import_mapping(mapping, tmp_path / "o")
    _csv(path, ["t", "u", "y"], t[::-1], t, t)
    with pytest.raises(
        ImportDataError, match=r"'u' \(time 't'\) of .*rec\.csv: time does not increase at sample 1"
    ):
        import_mapping(mapping, tmp_path / "o")
    _csv(path, ["t", "u", "y"], t, 100 * np.ones(t.size) * 0.2, t)
    with pytest.raises(
        ImportDataError,
        match=r"a duty of 20 \.\. 20 after unit 'fraction': expected 0 \.\. 1 "
        r"\(is the unit '%'\?\)",
    ):
        import_mapping(mapping, tmp_path / "o")
    _write(path, "t;u;y\n0;0;0\n")
    with pytest.raises(
        ImportDataError, match=r"1 column\(s\) \(delimiter ',': is it ';'\? set delimiter\)"
    ):
        import_mapping(mapping, tmp_path / "o")


def test_a_units_row_under_the_header_is_skipped_when_asked(tmp_path: Path):
    path, _ = _simple(tmp_path, n=100)
    lines = path.read_text().splitlines()
    _write(path, "\n".join([lines[0], "s,1,1", *lines[1:]]) + "\n")
    mapping = _write(tmp_path / "map.toml", MAPPING.format(file=path.name))
    with pytest.raises(ImportDataError, match=r"row 2, column 't': 's' is not a number \(a units"):
        import_mapping(mapping, tmp_path / "a")
    text = mapping.read_text().replace(
        '[[record]]\nname = "r"', '[[record]]\nname = "r"\nskip_rows = 1'
    )
    msgs = _import(_write(mapping, text), tmp_path / "b")
    assert _column(msgs, "strain").size == 3


def test_a_time_column_in_ms_read_as_seconds_is_refused_not_imported(tmp_path: Path):
    t_ms = np.arange(0, 3000, 10.0)
    _csv(tmp_path / "rec.csv", ["t", "i", "y"], t_ms, np.full(t_ms.size, 100.0), t_ms * 1e-6)
    mapping = _conversion_mapping(tmp_path, 'quantity = "strain"\nunit = "fraction"')
    _write(mapping, mapping.read_text().replace('unit = "ms"', 'unit = "s"', 1))
    with pytest.raises(
        ImportDataError, match=r"99667 periods of 0\.03 s from 300 output samples.*time units"
    ):
        import_mapping(mapping, tmp_path / "o")


def test_a_latin_1_csv_needs_its_encoding_named(tmp_path: Path):
    path, _ = _simple(tmp_path, n=100)
    text = path.read_text().replace("t,u,y", "t,u,y,T_\u00b0C", 1)
    path.write_bytes(text.encode("latin-1"))
    mapping = _write(tmp_path / "map.toml", MAPPING.format(file=path.name))
    with pytest.raises(ImportDataError, match=r"not utf-8 text .*set encoding, e\.g\. 'latin-1'"):
        import_mapping(mapping, tmp_path / "a")
    _write(mapping, 'encoding = "latin-1"\n' + mapping.read_text())
    assert _column(_import(mapping, tmp_path / "b"), "strain").size == 3
    _write(mapping, mapping.read_text().replace("latin-1", "klingon"))
    with pytest.raises(ConfigError, match=r"encoding = 'klingon': unknown text encoding"):
        load_mapping(mapping)
    _write(mapping, mapping.read_text().replace("klingon", "rot13"))
    with pytest.raises(ConfigError, match=r"encoding = 'rot13': 'rot-13' is a codec, not a text"):
        load_mapping(mapping)


def test_existing_logs_are_kept_unless_forced(tmp_path: Path, capsys):
    path, _ = _simple(tmp_path)
    mapping = str(_write(tmp_path / "map.toml", MAPPING.format(file=path.name)))
    assert main(["import", mapping, "--quiet"]) == 0  # default folder: imported/ beside it
    log = tmp_path / "imported" / "r.mcap"
    first = log.read_bytes()
    err = _cli_error(capsys, mapping)
    assert "r.mcap: already there (use --force" in err
    assert log.read_bytes() == first
    assert main(["import", mapping, "--force", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["records"][0]["summary"]["periods"] == 33


def test_the_command_refuses_without_a_traceback_in_a_real_process(tmp_path: Path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    _write(tmp_path / "map.toml", "[input]\nkind = 'pwm'\n[[record]]\nname = 'r'\nfile = 'x.csv'\n")
    run = subprocess.run(
        [sys.executable, "-m", "smactl.cli", "import", str(tmp_path / "map.toml")],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2
    assert "Traceback" not in run.stderr
    assert "input.unit: required key is missing" in run.stderr
    assert "record[0].output: no [output] and no [record[0].output]" in run.stderr


def test_help_explains_with_an_example_mapping(capsys):
    with pytest.raises(SystemExit) as e:
        main(["import", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "example mapping" in text and "gauge_length_m" in text and "[[record]]" in text
