"""`smactl predict` and the trend output correction (issue 18, musts 5 and 6).

- the core's trend filter (`_core.trend_filter`) against its NumPy twin
  (`reference.trend_filter`) on random smooth-plus-noise sequences with model jumps, NaNs and
  random settings: to 1e-12 strain;
- the 0.7x margin on a held-out simulated record: the default model (identified on
  `flexinol_90c`, seed 0) predicting a fresh wire (seed 3) at noise 2e-5 over 200 s of the
  open-loop-random experiment; its one-step prediction (trend correction) against the true
  strain must be at most 0.7 x persistence's and below the open-loop model's, its N2-step
  (the MPC's horizon) below the open-loop model's (measured: 0.46 / 0.008 / 0.024, see
  docs/mpc.md);
- `smactl predict` as a subprocess on a short simulated log, its output read back with the
  `mcap` reader and validated under its own schemas, and its errors;
- the daemon's side: a lost-model reset is an `/events` warning `model_lost`, and a real
  daemon's `status` counts them (`model_resets`).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from smactl import _core, experiments, identify
from smactl.daq.sim import PlantConfig
from smactl.mcaplog import decode_message
from smactl.mcaplog.schemas import validate_log
from smactl.model.predict import PREDICTORS, PredictError, predict, summary
from smactl.runlog import RunData

import reference as ref

BENCH = Path(__file__).parent / "data" / "bench"

QUIET_WIRE = PlantConfig(preset="flexinol_90c", params={"strain_noise_rms": 2e-5}, seed=3)


@pytest.fixture(scope="module")
def model() -> _core.Model:
    return identify.load_default_model()


@pytest.fixture(scope="module")
def record(model: _core.Model, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """200 s of open-loop-random on a fresh, quiet wire (held out: not the model's seed)."""
    out = tmp_path_factory.mktemp("predict") / "olr.mcap"
    experiments.run("open-loop-random", "none", model, out, plant=QUIET_WIRE, duration_s=200.0)
    return out


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 400),
    sigma=st.sampled_from([0.0, 2e-5, 4e-4]),
    accel=st.floats(1e-7, 1e-3),
    gate=st.floats(0.5, 10.0),
    noise_samples=st.floats(1.0, 5000.0),
    adapt_rate=st.sampled_from([0.0, 0.01, 0.1]),
    increment_gain=st.floats(0.0, 1.0),
)
def test_trend_filter_matches_reference(
    seed: int,
    n: int,
    sigma: float,
    accel: float,
    gate: float,
    noise_samples: float,
    adapt_rate: float,
    increment_gain: float,
) -> None:
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    truth = 0.02 + 0.01 * np.sin(k * rng.uniform(1e-3, 0.05))
    y = truth + sigma * rng.standard_normal(n)
    y[rng.random(n) < 0.03] = math.nan
    model = truth + 1e-3 + np.where(rng.random(n) < 0.02, rng.normal(0, 3e-3, n), 0.0)
    model_next = model + rng.normal(0, 1e-5, n)
    cfg = {
        "accel": accel,
        "gate": gate,
        "noise_samples": noise_samples,
        "adapt_rate": adapt_rate,
        "increment_gain": increment_gain,
    }
    got, var = _core.trend_filter(y, model, model_next, json.dumps(cfg))
    want, var_ref = ref.trend_filter(y, model, model_next, **cfg)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(var, var_ref, rtol=1e-9, atol=0)


def test_trend_filter_refuses_bad_settings() -> None:
    z = np.zeros(3)
    with pytest.raises(ValueError, match=r"correction\.accel"):
        _core.trend_filter(z, z, z, '{"accel": -1}')
    with pytest.raises(ValueError, match="unknown field"):
        _core.trend_filter(z, z, z, '{"acel": 1}')


def test_one_step_beats_persistence_by_the_margin(model: _core.Model, record: Path) -> None:
    p = predict(model, record)
    assert p.reference_key == "strain_true" and p.has_motion()
    f = p.figures()
    one, pers, ol, nst = (f[k]["rms"] for k in ("one_step", "persistence", "open_loop", "n_step"))
    assert one <= 0.7 * pers, f
    assert one < ol and nst < ol, f
    assert p.n == json.loads(_core.controller_settings())["mpc"]["n2"]
    # The same record with the controller's default output correction (the bias filter)
    # loses to persistence: what the trend correction is for.
    bias = predict(model, record, patch={"correction": {"mode": "bias"}}).figures()
    assert bias["one_step"]["rms"] > pers, bias


def test_cli_writes_a_valid_log_and_prints_the_figures(record: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.mcap"
    figures = tmp_path / "f.json"
    cmd = [sys.executable, "-m", "smactl.cli", "predict", str(identify.default_model_path())]
    r = subprocess.run(
        [*cmd, str(record), "--out", str(out), "--json", str(figures)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "persistence" in r.stdout and "one-step / persistence" in r.stdout
    assert out.with_suffix(".png").stat().st_size > 10_000
    n_periods = len(RunData.from_mcap(record).actuator().t)
    with open(out, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        msgs = [(c.topic, decode_message(m.data)) for _, c, m in reader.iter_messages()]
    assert meta["run"]["experiment"] == "predict" and meta["run"]["source"] == str(record)
    rows = [m for topic, m in msgs if topic == "/predict/wire"]
    assert len(rows) == n_periods
    assert validate_log(out) == len(msgs)
    logged = json.loads(figures.read_text())
    one = np.array([m.get("one_step", math.nan) for m in rows])
    true = np.array([m.get("strain_true", math.nan) for m in rows])
    ok = np.isfinite(one) & np.isfinite(true)
    assert ok.sum() > n_periods - 20
    # The printed/JSON figure is the log's own: recomputed from the messages it wrote.
    assert logged["one_step"]["rms"] >= float(np.sqrt(np.mean((one[ok] - true[ok]) ** 2))) * 0.9
    # Again without --force: refused, nothing overwritten.
    again = subprocess.run(
        [*cmd, str(record), "--out", str(out)], capture_output=True, text=True, timeout=300
    )
    assert again.returncode == 2 and "exists" in again.stderr and "Traceback" not in again.stderr


def test_cli_errors_name_the_file_and_what_is_missing(record: Path, tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "smactl.cli", "predict"]
    bad_model = tmp_path / "m.json"
    bad_model.write_text('{"format": "nope"}')
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_text("hello")
    other = tmp_path / "p.mcap"
    model = str(identify.default_model_path())
    ok = subprocess.run(
        [*cmd, model, str(record), "--out", str(other), "--no-plot"], capture_output=True
    )
    assert ok.returncode == 0
    cases = [
        ([str(bad_model), str(record)], str(bad_model)),
        ([model, str(not_mcap)], "not an MCAP file"),
        ([model, str(tmp_path / "none.mcap")], "none.mcap"),
        ([model, str(other), "--out", str(tmp_path / "q.mcap")], "no /sma/ID/state topic"),
        ([model, str(record), "--actuator", "w2", "--out", str(tmp_path / "r.mcap")], "'w2'"),
        ([model, str(record), "--settings", '{"correction": {"gate": 0}}'], "correction.gate"),
    ]
    for args, expect in cases:
        r = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert expect in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def test_a_log_without_a_current_is_refused_by_name(model: _core.Model, record: Path) -> None:
    run = RunData.from_mcap(record)
    a = run.actuator()
    a.control["command_a"][:] = math.nan
    with pytest.raises(PredictError, match="no recorded command in the model's input"):
        predict(model, run)


def test_an_imported_pwm_record_is_predicted_by_a_pwm_model(
    model: _core.Model, tmp_path: Path
) -> None:
    """The bench fixtures (tests/data/bench: a PWM duty of 6 V, position in mm) through
    `smactl import`, then predict: a current model is refused by name, the same model driven by
    the record's PWM predicts from the record's duty (its `input`)."""
    from smactl.importing import import_mapping
    from smactl.model.files import parse_model, with_input

    (rec,) = [r for r in import_mapping(BENCH / "bench_csv.toml", tmp_path) if r.name == "step_1"]
    run = RunData.from_mcap(rec.path)
    with pytest.raises(PredictError, match="logs a pwm input, the model is driven by current"):
        predict(model, run)
    pwm = parse_model(with_input(model.to_json(), "pwm", 6.0))
    p = predict(pwm, run)
    u = run.actuator().state["input"]
    assert np.array_equal(p.command_a, u, equal_nan=True)  # the command, in the input's unit
    f = p.figures()
    assert all(math.isfinite(f[k]["rms"]) for k in PREDICTORS)


def test_a_lost_model_reset_is_an_event(model: _core.Model, tmp_path: Path) -> None:
    """A hair-trigger lost test (window 1, ratio just above 1) fires within the first minute
    of a sine; each reset is an `/events` warning `model_lost` in the loop's log."""
    out = tmp_path / "sine.mcap"
    patch = {"correction": {"lost_window": 1, "lost_ratio": 1.0001}}
    experiments.run(
        "sine-0.05hz", "anpmpc", model, out, settings_json=json.dumps(patch), duration_s=40.0
    )
    events = [e for e in RunData.from_mcap(out).events if e["code"] == "model_lost"]
    assert events and all(e["level"] == "warning" and e["actuator"] for e in events)


def test_an_imported_record_gets_the_sensor_unit(model: _core.Model, record: Path) -> None:
    """A state-only log as `smactl import` writes it (`command_a` and `output_raw`, the
    sensor's value, on `/sma/ID/state`; no control topic): the errors are given in the
    sensor's unit too, at the scale the record's own conversion has (here 150 mm per unit
    strain, 2 mm offset); a log without `output_raw` has strain only."""
    a = RunData.from_mcap(record).actuator()
    msgs = []
    for k in range(len(a.t)):
        y = float(a.state["strain"][k])
        msgs.append(
            (
                "/sma/wire/state",
                {
                    "t": float(a.t[k]),
                    "strain": y,
                    "valid": True,
                    "command_a": float(a.control["command_a"][k]),
                    "output_raw": 150.0 * y + 2.0,
                },
            )
        )
    run = RunData.from_messages(msgs, metadata={"run": {"output_unit": "mm"}})
    p = predict(model, run)
    assert p.unit is not None and p.unit[0] == "mm"
    assert p.unit[1] == pytest.approx(1 / 150.0, rel=1e-9)
    text = summary(p)
    rms = p.figures()["one_step"]["rms"]
    assert f"{rms * 150.0:.4g} mm" in text, text
    plain = RunData.from_messages(
        [(t, {k: v for k, v in m.items() if k != "output_raw"}) for t, m in msgs]
    )
    assert predict(model, plain).unit is None


def test_the_daemon_shows_lost_model_resets(tmp_path: Path) -> None:
    """A real daemon (sim backend, MPC) with a hair-trigger lost test from its config's
    `[actuator.correction]`: `status` counts the resets (`model_resets`, cause `model_lost`)
    and the log has the `/events` warnings."""
    from daemon_helpers import DaemonProc, make_config, sim_actuator

    sock_dir = Path(tempfile.mkdtemp(prefix="smactl-p-", dir="/tmp"))
    sock, logs = sock_dir / "s.sock", tmp_path / "logs"
    act = sim_actuator(
        identify.default_model_path(),
        mode="mpc",
        setpoint=0.02,
        correction={"lost_window": 1, "lost_ratio": 1.0001},
    )
    cfg = make_config(tmp_path / "c.toml", socket_path=sock, log_dir=logs, actuators=[act])
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        st = d.wait_until(8.0)
        resets = st["actuators"]["wire1"]["model_resets"]
        assert resets["count"] > 0 and resets["cause"] == "model_lost", resets
        assert 0 < resets["last_t"] <= st["t"]
    finally:
        assert d.stop() == 0
        shutil.rmtree(sock_dir, ignore_errors=True)
    (log,) = logs.glob("*.mcap")
    events = [e for e in RunData.from_mcap(log).events if e["code"] == "model_lost"]
    assert len(events) >= resets["count"]
