"""`smactl export LOG... --parquet DIR`: real logs (the sim logs of tests/data/pre-reshape, one of
them cut short as a killed run leaves it) through the real CLI, the tables read back with pyarrow
and queried with DuckDB over the folder of runs, as docs/export.md shows."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from smactl.cli.commands.common import ExitCode
from smactl.export import export_parquet, table_name
from smactl.mcaplog import read_log

FIXTURES = Path(__file__).resolve().parent / "data" / "pre-reshape"
LOGS = ("steps--anpmpc", "open-loop-random--none")


def smactl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "smactl.cli", *args], capture_output=True, text=True, timeout=120
    )


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    """A folder of runs: the two fixture logs, and the first one cut in the middle."""
    folder = tmp_path / "runs"
    folder.mkdir()
    for name in LOGS:
        shutil.copy(FIXTURES / f"{name}.mcap", folder / f"{name}.mcap")
    data = (FIXTURES / f"{LOGS[0]}.mcap").read_bytes()
    (folder / "killed.mcap").write_bytes(data[: len(data) // 2])
    return folder


def test_a_folder_of_runs_becomes_one_table_per_topic(runs, tmp_path):
    out = tmp_path / "tables"
    r = smactl("export", str(runs), "--parquet", str(out))
    assert r.returncode == 0, r.stderr
    assert "killed.mcap: cut short" in r.stdout and "3 log(s), 4 table(s)" in r.stdout
    assert sorted(p.name for p in out.iterdir()) == [
        "events.parquet",
        "runs.parquet",
        "sma.wire.control.parquet",
        "sma.wire.state.parquet",
    ]
    logs = {p.stem: read_log(p) for p in sorted(runs.glob("*.mcap"))}
    assert not logs["killed"].complete and logs["killed"].messages
    for topic in ("/sma/wire/state", "/sma/wire/control", "/events"):
        table = pq.read_table(out / f"{table_name(topic)}.parquet")
        assert table.column_names[:2] == ["run", "log_time_ns"]
        rows = table.to_pylist()
        # Every log's messages, in file order, each value as logged (None: left out).
        for run, log in logs.items():
            mine = [row for row in rows if row["run"] == run]
            logged = [m for m in log.messages if m.topic == topic]
            assert len(mine) == len(logged), (topic, run)
            for row, m in zip(mine, logged, strict=True):
                assert row["log_time_ns"] == m.log_time_ns
                assert {k: row[k] for k in m.data} == m.data, (topic, run)
    state = pq.read_table(out / "sma.wire.state.parquet").schema
    assert str(state.field("strain").type) == "double" and str(state.field("mode").type) == "string"
    assert str(state.field("valid").type) == "bool"
    preview = state.field("setpoint_preview").type
    assert pa.types.is_list(preview) and preview.value_type == pa.float64()
    meta = pq.read_table(out / "runs.parquet").to_pylist()
    assert [(m["run"], m["complete"], m["experiment"]) for m in meta] == [
        ("killed", False, "steps"),
        ("open-loop-random--none", True, "open-loop-random"),
        ("steps--anpmpc", True, "steps"),
    ]
    assert [m["messages"] for m in meta] == [len(log.messages) for log in logs.values()]

    # The docs' DuckDB query over the folder's tables: the RMS tracking error per run, as
    # computed here from the logs themselves.
    query = (
        "SELECT s.run, r.controller, count(*) AS periods, "
        "sqrt(avg((s.strain - s.setpoint) ^ 2)) AS rms "
        f"FROM '{out}/sma.wire.state.parquet' s JOIN '{out}/runs.parquet' r USING (run) "
        "WHERE s.setpoint IS NOT NULL AND s.strain IS NOT NULL GROUP BY ALL ORDER BY s.run"
    )
    got = duckdb.sql(query).fetchall()
    want = []
    for run, log in logs.items():
        pairs = [
            (s["strain"], s["setpoint"])
            for s in log.topic("/sma/wire/state")
            if s["setpoint"] is not None and s["strain"] is not None
        ]
        if pairs:
            rms = math.sqrt(sum((y - r) ** 2 for y, r in pairs) / len(pairs))
            controller = log.metadata["run"]["controller"]
            want.append((run, controller, len(pairs), rms))
    assert [g[:3] for g in got] == [w[:3] for w in want] and len(got) == 2
    for g, w in zip(got, want, strict=True):
        assert g[3] == pytest.approx(w[3], rel=1e-12) and g[3] > 1e-4


def test_bad_paths_and_existing_tables_are_one_line_each(runs, tmp_path):
    out = tmp_path / "tables"
    r = smactl("export", str(tmp_path / "nope.mcap"), "--parquet", str(out))
    assert r.returncode == ExitCode.USAGE and "nope.mcap: no such log file or folder" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = smactl("export", str(empty), "--parquet", str(out))
    assert r.returncode == ExitCode.USAGE and "a folder without any .mcap log" in r.stderr
    text = tmp_path / "notes.mcap"
    text.write_text("not a log\n")
    r = smactl("export", str(text), "--parquet", str(out))
    assert r.returncode == ExitCode.FAILED and "notes.mcap: not an MCAP log" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    export_parquet([runs / f"{LOGS[0]}.mcap"], out)
    r = smactl("export", str(runs / f"{LOGS[1]}.mcap"), "--parquet", str(out))
    assert r.returncode == ExitCode.USAGE and "runs.parquet: exists (use --force" in r.stderr
    assert pq.read_table(out / "runs.parquet").num_rows == 1  # untouched
    r = smactl("export", str(runs / f"{LOGS[1]}.mcap"), "--parquet", str(out), "--force")
    assert r.returncode == 0, r.stderr
    assert pq.read_table(out / "runs.parquet")["run"].to_pylist() == [LOGS[1]]


def test_two_logs_of_one_name_are_told_apart_by_their_path(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        shutil.copy(FIXTURES / f"{LOGS[1]}.mcap", d / "run.mcap")
    result = export_parquet([a / "run.mcap", b / "run.mcap"], tmp_path / "t")
    runs = pq.read_table(result.tables["events"][0])["run"].to_pylist()
    assert runs == [str(a / "run.mcap"), str(b / "run.mcap")]
