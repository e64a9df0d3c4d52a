"""The oracle's floor beside every tracking figure (docs/experiments.md, "The floor in every
report"): the demo report's `ANPMPC / floor` column on runs whose figures are known in closed
form, and `smactl sim`'s summary against an oracle run made separately."""

from __future__ import annotations

from pathlib import Path

import pytest

from smactl import experiments
from smactl.cli import main
from smactl.experiments import report
from smactl.experiments.report import ExperimentRun, ReportSections, fmt, metrics_for_run
from smactl.model import load_model
from smactl.runlog import RunData
from test_report import _run, steps_expected, steps_run

MODEL = Path(__file__).resolve().parents[1] / "python" / "smactl" / "data" / "default_model.json"
TAUS = {"anpmpc": 0.5, "pid": 1.0, "oracle": 0.3}


def test_the_summary_has_each_tracking_figure_over_the_floor() -> None:
    runs = [
        ExperimentRun("steps", c, _run(steps_run(tau, 0.3, 4.0), "steps"), "wire")
        for c, tau in TAUS.items()
    ]
    header, rows = report.summary_rows(ReportSections(experiments=runs))
    assert header == [
        "metric",
        "thesis",
        "smactl ANPMPC",
        "PID",
        "floor (oracle)",
        "ANPMPC / floor",
    ]
    table = {r[0]: r[1:] for r in rows}
    want = {c: steps_expected(tau, 0.3, 4.0) for c, tau in TAUS.items()}
    for key in report.TRACKING_KEYS:
        a, o = want["anpmpc"][key], want["oracle"][key]
        got = table[report.label(key, "steps")]
        assert got[1:] == [fmt(key, want[c][key]) for c in TAUS] + [f"{a / o:.2f}"], key
    # The steps' max error is the largest step for every controller: the ratio 1.
    assert table[report.label("max_error", "steps")][-1] == "1.00"
    assert table[report.label("current_rms_a", "steps")][-1] == report.DASH
    # Without the oracle, no such column (the demo always runs it).
    header2, _ = report.summary_rows(ReportSections(experiments=runs[:2]))
    assert report.RATIO_COLUMN not in header2


def _printed(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.splitlines():
        if "(strain)" in line:
            label, rest = line.split(")", 1)
            rows[label + ")"] = rest.split()
    return rows


def test_smactl_sim_prints_each_figure_beside_the_floor(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    args = ["--model", str(MODEL), "--duration", "15", "--seed", "3", "--quiet"]
    scen = ["--scenario", "wave-load"]
    assert main(["sim", "sine-0.05hz", *args, *scen, "--out", str(tmp_path / "a.mcap")]) == 0
    rows = _printed(capsys.readouterr().out)
    floor = experiments.run(
        "sine-0.05hz",
        "oracle",
        load_model(MODEL),
        tmp_path / "o.mcap",
        seed=3,
        scenario="wave-load",
        duration_s=15.0,
    )
    f = metrics_for_run(RunData.from_mcap(floor.path))
    mine = metrics_for_run(RunData.from_mcap(tmp_path / "a.mcap"))
    for key in ("rms", "max_error"):
        assert rows[report.label(key)] == [
            fmt(key, mine[key]),
            fmt(key, f[key]),
            report.ratio_text(mine[key], f[key]),
        ], key
    assert main(["sim", "sine-0.05hz", *args, "--no-floor", "--out", str(tmp_path / "b.mcap")]) == 0
    text = capsys.readouterr().out
    assert _printed(text)[report.label("rms")][1:] == ["n/a", "n/a"]
    assert "(--no-floor: the oracle was not run)" in text
