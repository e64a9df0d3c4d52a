"""The whole simulated campaign (`run_sensing_demo`, as `smactl demo` runs it) on the default
shaft: the thesis's figures met at the simulated noise level, the warm-up drift comparable to
the thesis's and reduced at least tenfold by the compensation, from the logs it wrote."""

import json
import re

import numpy as np
import pytest
from mcap.reader import make_reader

from smactl.sensing import run_sensing_demo
from smactl.sensing.pipeline import EXPERIMENTS
from smactl.sensing.report import THESIS


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensing-demo")
    return out, run_sensing_demo(out, seed=0)


def test_thesis_force_figures_are_met(demo):
    _, m = demo
    s = m["summary"]
    assert s["rms_x_n"] <= THESIS["rms_x_n"]
    assert s["rms_y_n"] <= THESIS["rms_y_n"]
    assert s["tip_rms_n"] <= THESIS["tip_rms_n"]
    assert s["resolution_n"] <= THESIS["resolution_n"]
    # Every 5 g step of the 0-50 g staircase is resolved.
    r = m["experiments"]["resolution"]
    assert r["steps_resolved"] == r["steps"] == 10


def test_gauge_factor_is_recovered(demo):
    s = demo[1]["summary"]
    lo, hi = s["gauge_factor_ci95"]
    assert lo <= 3.56 <= hi and hi - lo < 0.05
    assert abs(s["gauge_factor"] - THESIS["gauge_factor"]) < 0.01
    assert s["hysteresis_fs"] < 0.01 and s["linearity_fs"] < 0.005


def test_calibration_recovers_the_true_t(demo):
    rec = demo[1]["experiments"]["calibration"]["recovery"]
    assert rec["within_4se"] and rec["max_abs_z"] <= 4.0
    assert rec["chi2_8dof"] <= 26.12
    assert np.abs(rec["bound_4se"]).max() < 0.01 * np.abs(rec["t_true"]).max()


def test_warmup_drift_is_the_thesis_s_and_compensated_tenfold(demo):
    s = demo[1]["summary"]
    assert s["drift_x_500s_n"] == pytest.approx(THESIS["drift_x_500s_n"], rel=0.25)
    assert s["drift_y_500s_n"] == pytest.approx(THESIS["drift_y_500s_n"], rel=0.25)
    assert min(s["drift_reduction_500s"]) >= 10
    # Not only at 500 s: the largest 1 s drift over the run is reduced tenfold too.
    assert min(s["drift_reduction_max"]) >= 10
    # After a 20 min warm-up the drift is small without compensation (Figure 3.12(b)).
    assert abs(s["drift_warm_x_500s_n"]) < 0.1 * abs(s["drift_x_500s_n"])
    assert abs(s["drift_warm_y_500s_n"]) < 0.1 * abs(s["drift_y_500s_n"])


def test_published_forces_replay_bit_for_bit(demo):
    v = demo[1]["experiments"]["validation"]
    assert v["published_vs_recomputed_max_n"] == 0.0


def test_outputs_are_real_files(demo):
    out, m = demo
    for name in m["figures"].values():
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(m["figures"]) == {
        "gauge_factor",
        "calibration",
        "validation",
        "orientations",
        "resolution",
        "drift",
    }
    md = (out / "sensing-report.md").read_text()
    assert "| force RMS x (validation) |" in md and "27 mN" in md and "35.9399" in md
    saved = json.loads((out / "sensing-metrics.json").read_text())
    assert saved["summary"]["rms_x_n"] == m["summary"]["rms_x_n"]
    logs = sorted(out.glob("*.mcap"))
    # One log per experiment of the campaign, the warm-up one per run (two).
    warmups = ["sensing-warmup-1", "sensing-warmup-2"]
    names = [n for e in EXPERIMENTS for n in (warmups if e == "sensing-warmup" else [e])]
    assert [p.name for p in logs] == sorted(f"{e}--none.mcap" for e in names)
    with (out / "sensing-validation--none.mcap").open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"/sensor/shaft/raw", "/sensor/shaft/force"}
        meta = {x.name: x.metadata for x in reader.iter_metadata()}
        assert meta["run"]["experiment"] == "sensing-validation"
        names = {a.name for a in reader.iter_attachments()}
        assert names == {"shaft.json", "calibration.json"}


def test_the_demo_report_carries_the_sensing_table_and_its_figures(demo, tmp_path):
    from smactl.experiments import report
    from smactl.experiments.demo import _sensing_md

    out, m = demo
    section = _sensing_md(m)
    assert "| tip force RMS, 6 orientations | " in section and "| 32 mN |" in section
    links = re.findall(r"!\[[^]]*\]\((sensing/[^)]+)\)", section)
    assert len(links) == len(m["figures"]) > 0
    # As `smactl demo` lays it out: the campaign in `sensing/` beside the report.
    for link in links:
        assert (out / link.removeprefix("sensing/")).is_file(), link
    path = report.write_report(tmp_path, report.ReportSections(extra_md=[section]))
    text = path.read_text()
    assert text.index("## Summary") < text.index("## Nitinol force sensing")
