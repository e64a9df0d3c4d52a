"""`smactl sensor calibrate | gauge-factor | report` on real MCAP files written by a short
simulated campaign, in-process and as a subprocess, with their error messages."""

import argparse
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from smactl.daq.shaft import SIX_ORIENTATIONS, Campaign, ShaftParams
from smactl.sensing import cli, pipeline
from smactl.sensing.calibrate import t_error_z
from smactl.sensing.demo import write_campaign
from smactl.sensing.files import load_calibration
from smactl.sensing.logs import SensingLogWriter, read_log

SHORT = Campaign(
    calibration_s=40.0,
    validation_s=20.0,
    drift_s=120.0,
    warmup_fit_s=200.0,
    warmup_fit_runs=1,
    orientation_masses_kg=(0.0, 0.1, 0.2, 0.3),
    resolution_masses_kg=(0.0, 0.005, 0.01, 0.015),
    orientations=SIX_ORIENTATIONS[:3],
)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("sensing-cli")
    return out, write_campaign(out, seed=3, campaign=SHORT)


def parse(*argv):
    parser = argparse.ArgumentParser(prog="smactl")
    cli.add_subcommands(parser.add_subparsers(dest="command", required=True).add_parser("sensor"))
    args = parser.parse_args(["sensor", *map(str, argv)])
    args.argv = list(map(str, argv))
    return args


def call(*argv):
    out, err = io.StringIO(), io.StringIO()
    args = parse(*argv)
    code = args.func(args, out, err)
    return code, out.getvalue(), err.getvalue()


def test_calibrate_writes_a_file_that_recovers_the_true_t(logs, tmp_path):
    _, paths = logs
    target = tmp_path / "T.json"
    code, out, err = call("calibrate", paths["calibration"], "--out", target)
    assert code == 0, err
    assert "wrote" in out and "condition number" in out and err == ""
    cal = load_calibration(target)
    assert cal.drift is None and cal.sensor == "shaft"
    assert cal.provenance["log_sha256"] and cal.fit["n_fit"] > 0
    # The file's T against the simulated shaft's true T, by the file's own standard errors.
    se = np.asarray(cal.fit["t_standard_error"])
    z = (cal.t - ShaftParams().true_t()) / se
    assert np.abs(z).max() <= 4.0
    # The fit on the log equals a direct fit (the CLI adds nothing).
    direct, fit = pipeline.calibrate_from_log(paths["calibration"])
    assert np.array_equal(direct.t, cal.t)
    assert np.abs(t_error_z(fit, ShaftParams().true_t())[0]).max() <= 4.0


def test_calibrate_with_warmup_logs_fits_the_drift(logs, tmp_path):
    _, paths = logs
    target = tmp_path / "T.json"
    code, out, err = call(
        "calibrate", paths["calibration"], "--out", target, "--warmup", *paths["warmup"]
    )
    assert code == 0, err
    cal = load_calibration(target)
    assert cal.drift is not None and "drift model: tau" in out
    # Calibrated after 20 min: the thermal state at the offsets is nearly steady.
    assert min(cal.drift.state_at_offsets) > 0.99
    chain = cal.chain()
    assert chain.drift_compensated


def test_gauge_factor_command(logs, tmp_path):
    _, paths = logs
    code, out, _ = call("gauge-factor", paths["gauge_factor"])
    assert code == 0 and out.startswith("gauge factor 3.5")
    png = tmp_path / "gf.png"
    code, out, _ = call("gauge-factor", paths["gauge_factor"], "--json", "--plot", png)
    m = json.loads(out)
    assert abs(m["gauge_factor"] - 3.56) < 0.02 and len(m["cycle_gauge_factors"]) == 5
    assert png.read_bytes()[:4] == b"\x89PNG"
    code, _, err = call("gauge-factor", paths["validation"])
    assert code == 2 and "no /sensor/shaft/stretch topic" in err


@pytest.mark.parametrize(
    ("key", "fields"),
    [
        ("validation", {"rms_n", "bias_n", "r2", "published_vs_recomputed_max_n"}),
        ("orientations", {"rms_resultant_n", "per_orientation"}),
        ("resolution", {"resolution_n", "steps_resolved", "p2p_n"}),
        ("drift_switch_on", {"uncompensated", "compensated", "reduction_at_s"}),
        ("drift_warm", {"uncompensated"}),
        ("calibration", {"condition_number", "recovery", "t_standard_error"}),
        ("gauge_factor", {"gauge_factor", "ci95", "hysteresis_fs"}),
    ],
)
def test_report_on_every_log(logs, tmp_path, key, fields):
    _, paths = logs
    code, out, err = call(
        "report",
        paths[key],
        "--calibration",
        paths["calibration_file"],
        "--json",
        "--out",
        tmp_path,
    )
    assert code == 0, err
    m = json.loads(out)
    assert fields <= set(m), set(m)
    assert "series" not in m
    for name in m["figures"].values():
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    if key == "validation":
        assert m["published_vs_recomputed_max_n"] == 0.0
        assert max(m["rms_n"]) < 0.027


def test_report_markdown_and_attached_calibration(logs):
    _, paths = logs
    # The validation log carries the calibration it was recorded with.
    code, out, _ = call("report", paths["validation"])
    assert code == 0 and "| force RMS x (validation) |" in out and "27 mN" in out
    code, _, err = call("report", paths["drift_switch_on"], "--json")
    assert code == 0, err
    # The calibration log has none attached: the command says what to give.
    code, _, err = call("report", paths["warmup"][0])
    assert code == 2 and "give a calibration" in err


def test_errors_name_the_file_and_the_problem(logs, tmp_path):
    _, paths = logs
    code, _, err = call("report", tmp_path / "missing.mcap")
    assert code == 2 and "missing.mcap: no such file" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    code, _, err = call("calibrate", junk, "--out", tmp_path / "T.json")
    assert code == 2 and "not a readable MCAP file" in err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "smactl-sensor-calibration", "version": 9}))
    code, _, err = call("report", paths["validation"], "--calibration", bad)
    assert code == 2 and "version = 9: unsupported" in err
    code, _, err = call("report", paths["validation"], "--id", "other")
    assert code == 2 and "no topics for sensor 'other'" in err
    # A log without a no-load phase cannot give offsets.
    nol = tmp_path / "noload.mcap"
    with SensingLogWriter(nol, "mine") as w:
        n = 300
        w.write_raw(np.arange(n) / 250, np.zeros((n, 4)), np.zeros((n, 2)), np.full(n, "random"))
    code, _, err = call("calibrate", nol, "--out", tmp_path / "T.json")
    assert code == 2 and "no samples of phase 'no-load'" in err
    assert not (tmp_path / "T.json").exists()


def test_cli_as_a_subprocess(logs):
    _, paths = logs
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "smactl.sensing.cli",
            "sensor",
            "gauge-factor",
            str(paths["gauge_factor"]),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert abs(json.loads(r.stdout)["gauge_factor"] - 3.56) < 0.02
    r = subprocess.run(
        [sys.executable, "-m", "smactl.sensing.cli", "sensor", "report", "/nonexistent.mcap"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 2 and "no such file" in r.stderr


def test_logs_read_back_what_was_written(tmp_path):
    path = tmp_path / "x.mcap"
    rng = np.random.default_rng(0)
    t = np.arange(1, 101) / 250
    v = rng.normal(size=(100, 4))
    ref = rng.normal(size=(100, 2))
    ref[5] = np.nan
    with SensingLogWriter(path, "sensing-validation", "tool7", switch_on_t=-12.5) as w:
        w.write_raw(t, v, ref, np.full(100, "random"))
        w.write_force(t, ref, v, True)
        w.attach("calibration.json", b"{}")
    log = read_log(path)
    assert log.sensor_id == "tool7" and log.switch_on_t == -12.5 and log.sample_hz == 250.0
    assert np.array_equal(log.raw["t"], t) and np.array_equal(log.raw["volts"], v)
    assert np.array_equal(log.raw["reference_n"], ref, equal_nan=True)
    assert np.array_equal(log.force["strain"], v) and log.force["drift_compensated"].all()
    assert log.attachments == {"calibration.json": b"{}"}
    assert log.experiment == "sensing-validation"
