"""Sensor channels in the daemon (issue 6, thesis Chapter 3): the sim backend's simulated shaft,
the calibration file produced by `smactl sensor calibrate` on a simulated campaign, the daemon as
a subprocess publishing `/sensor/ID/force`, its log read back with the mcap library and judged
against the known applied load; the CAN emulator's bridge frames through the same chain."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daemon_helpers import PYTHON, DaemonProc, make_config, smactl
from daemon_logs import events, only_log, validate_all
from smactl import _core
from smactl.daq.base import BridgeSample
from smactl.daq.shaft import Loads, ShaftParams, ShaftSimulator, no_load, random_hand
from smactl.daq.sim import SimBackend
from smactl.mcaplog import read_log
from smactl.sensing.channel import SensorChannel, warm_state
from smactl.sensing.demo import record
from smactl.sensing.files import CalibrationFile, DriftSpec, load_calibration

LOAD_N = (0.6, -0.4)


@pytest.fixture(scope="module")
def calibration(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibration file with a drift model, made by `smactl sensor calibrate` (the real CLI)
    from a simulated campaign: one cold no-load switch-on to fit the drift, one warm
    calibration log with the reference F/T sensor."""
    out = tmp_path_factory.mktemp("sensor-cal")
    p = ShaftParams()
    rng = np.random.default_rng(1)
    record(ShaftSimulator(p, seed=11), no_load(300.0), out / "warm1.mcap", "sensing-warmup")
    session = ShaftSimulator(p, seed=12, t_on_s=1200.0)
    loads = Loads.concat([no_load(5.0), random_hand(60.0, rng)])
    record(session, loads, out / "cal.mcap", "sensing-calibration", reference="ft")
    target = out / "T.json"
    r = subprocess.run(
        [
            *(PYTHON, "-m", "smactl.cli", "sensor", "calibrate", str(out / "cal.mcap")),
            *("--out", str(target), "--warmup", str(out / "warm1.mcap")),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert load_calibration(target).drift is not None
    return target


def sensor_config(tmp_path: Path, sock: Path, model: Path, cal: Path | None, **shaft) -> Path:
    opts = {"seed": 3, "sensors": {"shaft": {"load": list(LOAD_N), "seed": 5, **shaft}}}
    sensor = {"name": "shaft", "switched_on_s": float(shaft.get("t_on_s", 0.0))}
    if cal is not None:
        sensor["calibration"] = cal
    return make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        actuators=[{"name": "wire1", "model": model, "mode": "pid", "setpoint": 0.03}],
        sensors=[sensor],
        options=opts,
        period_s=0.03,
    )


def forces(msgs: list[dict], t_min: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, forces (n, 2), volts (n, 4)) of the messages after `t_min` (the RC filter's settling
    after the load's step at t = 0)."""
    sel = [m for m in msgs if m["t"] >= t_min]
    return (
        np.array([m["t"] for m in sel]),
        np.array([[m["fx_n"], m["fy_n"]] for m in sel], dtype=float),
        np.array([m["volts"] for m in sel], dtype=float),
    )


# -- the daemon as a subprocess ---------------------------------------------------------------


def test_daemon_publishes_calibrated_drift_compensated_forces(
    tmp_path, sockdir, model_file, calibration
):
    """A constant tip load on a cold-switched-on shaft: the published forces match it within
    the calibration's own held-out RMS, strains per gauge match the beam model, the drift model
    is applied (and matters), and `smactl sensor report` reads the daemon's log."""
    sock = sockdir / "s.sock"
    cfg = sensor_config(tmp_path, sock, model_file, calibration)
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        st_ = d.wait_until(4.0)
        s = st_["sensors"]["shaft"]
        assert s["drift_compensated"] and s["samples"] > 500 and s["bad_samples"] == 0
        assert s["calibration"] == str(calibration)
    finally:
        code = d.stop()
    assert code == 0, d.stderr
    path = only_log(tmp_path / "logs")
    log = read_log(path)
    validate_all(log)
    assert log.attachments["calibration/shaft.json"] == calibration.read_bytes()
    assert log.metadata["run"]["sensor.shaft.switched_on_s"] == "0.0"
    msgs = log.topic("/sensor/shaft/force")
    # 250 Hz on the backend's clock, no sample lost or repeated.
    t_all = np.array([m["t"] for m in msgs])
    assert len(msgs) >= 4.0 * 250 - 10
    assert np.allclose(np.diff(t_all), 0.004, atol=1e-9)
    assert all(m["drift_compensated"] is True for m in msgs)
    assert all(len(m["strain"]) == 4 and all(map(math.isfinite, m["strain"])) for m in msgs)

    cal = load_calibration(calibration)
    bound = np.asarray(cal.fit["holdout"]["rms_n"])  # the calibration's stated accuracy
    _, f, v = forces(msgs)
    err = f - np.asarray(LOAD_N)
    assert np.all(np.abs(err.mean(axis=0)) < bound), err.mean(axis=0)
    assert np.all(np.sqrt((err**2).mean(axis=0)) < 3 * bound)
    # Without the drift model (offsets taken warm, shaft cold) the same volts are far off.
    raw = cal.calibration().apply_batch(v) - np.asarray(LOAD_N)
    assert np.all(np.abs(raw.mean(axis=0)) > 3 * np.abs(err.mean(axis=0)))
    assert np.abs(raw.mean(axis=0)).max() > 0.05

    # Strain per gauge against the beam model (3.4) through the shaft's true bridges.
    p = ShaftParams()
    expected = p.load_matrix() @ np.array([*LOAD_N, 0.0, 0.0]) / p.bridge().volts_per_strain()
    strain = np.array([m["strain"] for m in msgs if m["t"] >= 0.05]).mean(axis=0)
    assert np.allclose(strain, expected, rtol=0.05, atol=2e-7), (strain, expected)

    # `smactl sensor report` on the daemon's log: judged against the reference F/T sensor.
    r = smactl("sensor", "report", str(path), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["kind"] == "sensing-validation" and m["drift_compensated"] is True
    assert m["published_vs_recomputed_max_n"] < 1e-9
    assert np.all(np.asarray(m["rms_n"]) < 3 * bound)


def test_reload_swaps_a_changed_calibration_and_keeps_it_on_a_bad_file(
    tmp_path, sockdir, model_file, calibration
):
    """SIGHUP with a broken file: refused, the old chain keeps publishing. SIGHUP with a good
    file whose bridge-1 offset moved by 10 mV: the forces move by T[:, 0] * -0.01 V."""
    cal_path = tmp_path / "T.json"
    cal_path.write_bytes(calibration.read_bytes())
    sock = sockdir / "s.sock"
    cfg = sensor_config(tmp_path, sock, model_file, cal_path, t_on_s=1200.0)
    cal = load_calibration(cal_path)
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        d.wait_until(1.0)
        good = cal_path.read_text()
        cal_path.write_text(good.replace('"t":', '"t_typo":', 1))
        d.send(signal.SIGHUP)
        deadline = time.monotonic() + 20
        while d.status()["reload"]["count"] < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        st1 = d.status()
        assert st1["reload"]["ok"] is False and "sensor[0].calibration" in st1["reload"]["message"]
        t_bad = st1["t"]
        d.wait_until(t_bad + 1.0)
        moved = load_calibration(calibration)
        moved.offsets = moved.offsets + np.array([0.01, 0.0, 0.0, 0.0])
        moved.save(cal_path)
        d.send(signal.SIGHUP)
        while d.status()["reload"]["count"] < 2 and time.monotonic() < deadline + 20:
            time.sleep(0.05)
        st2 = d.status()
        assert st2["reload"]["ok"] is True, st2["reload"]
        t_new = st2["t"]
        d.wait_until(t_new + 1.0)
    finally:
        assert d.stop() == 0, d.stderr
    log = read_log(only_log(tmp_path / "logs"))
    validate_all(log)
    assert events(log, "reload_failed")
    loaded = events(log, "calibration_loaded")
    assert len(loaded) == 1 and loaded[0]["sensor"] == "shaft"
    msgs = log.topic("/sensor/shaft/force")
    before = [m for m in msgs if 0.1 < m["t"] < t_bad + 0.9]
    after = [m for m in msgs if m["t"] > t_new + 0.1]
    assert before and after
    # Forces published throughout the refused reload, by the old calibration.
    assert all(m["fx_n"] is not None for m in msgs)
    _, fb, vb = forces(before)
    _, fa, va = forces(after)
    assert np.allclose(fb, cal.calibration().apply_batch(vb), atol=2e-3)  # warm: drift ~0
    shift = (fa - moved.calibration().apply_batch(va)).mean(axis=0)
    assert np.allclose(shift, 0.0, atol=2e-3)
    expected = -0.01 * cal.t[:, 0]
    assert np.allclose(fa.mean(axis=0) - fb.mean(axis=0), expected, atol=0.01)


def test_config_check_refuses_a_bad_calibration_naming_the_key(tmp_path, sockdir, model_file):
    bad = tmp_path / "bad.json"
    p = ShaftParams()
    doc = CalibrationFile("shaft", [p.bridge()] * 4, p.true_t(), np.zeros(4)).to_dict()
    doc["t"][1] = doc["t"][1][:3]
    bad.write_text(json.dumps(doc))
    cfg = sensor_config(tmp_path, sockdir / "s.sock", model_file, bad)
    r = smactl("config", "check", str(cfg))
    assert r.returncode == 1
    text = r.stdout + r.stderr
    assert "sensor[0].calibration" in text and "t[1]" in text and "4 numbers" in text, text
    cfg.write_text(cfg.read_text().replace(str(bad), str(tmp_path / "missing.json")))
    r = smactl("config", "check", str(cfg))
    assert r.returncode == 1 and "sensor[0].calibration" in r.stdout + r.stderr


# -- the channel: no calibration, non-finite volts ------------------------------------------------


def _cal(drift: bool = True) -> CalibrationFile:
    p = ShaftParams()
    spec = DriftSpec((8.0, 140.0), np.arange(8.0).reshape(4, 2) * 1e-3, (0.9, 0.5))
    offsets = np.array([0.012, -0.02, 0.031, -0.008])
    return CalibrationFile("shaft", [p.bridge()] * 4, p.true_t(), offsets, spec if drift else None)


def test_channel_without_calibration_logs_volts_and_nulls():
    ch = SensorChannel("s", None)
    m = ch.step(BridgeSample(0.5, (0.1, 0.2, 0.3, 0.4)), 0.25, -1.0)
    # No forces or strains without a calibration: left out of the message (null in the schema's
    # terms: not required).
    assert m == {
        "t": 0.25,
        "drift_compensated": False,
        "volts": [0.1, 0.2, 0.3, 0.4],
    }
    assert ch.step(BridgeSample(math.nan, (0.1,) * 4, (1.0, 2.0)), 0.0, 7.0)["t"] == 7.0


def test_rust_chain_skips_non_finite_volts_but_advances_its_state():
    cal = _cal()
    a, b = cal.chain((0.1, 0.2)), cal.chain((0.1, 0.2))
    v = [0.02, -0.01, 0.03, 0.0]
    with pytest.raises(_core.SmactlError, match="bridge 2 voltage must be finite"):
        a.step([0.02, -0.01, math.nan, 0.0], 0.004, 1.0)
    b.step(v, 0.004, 1.0)
    assert a.state == b.state  # time passed; the bad value touched nothing
    assert a.step(v, 0.004, 1.0) == b.step(v, 0.004, 1.0)


finite = st.floats(-1.0, 1.0)
volt = st.one_of(finite, finite, finite, st.sampled_from([math.nan, math.inf, -math.inf]))


@given(st.lists(st.tuples(volt, volt, volt, volt), min_size=1, max_size=40), st.booleans())
def test_channel_outputs_equal_a_chain_fed_only_the_finite_samples(rows, drift):
    """Non-finite samples give null messages and leave the chain as if only the time had
    passed: every good sample's output equals a chain stepped over the good samples alone with
    the accumulated time."""
    cal = _cal(drift)
    ch = SensorChannel("s", cal, switched_on_s=30.0)
    ref = cal.chain(warm_state(cal, 30.0 + 0.004))
    dt_acc = 0.0
    for k, v in enumerate(rows):
        m = ch.step(BridgeSample(0.004 * (k + 1), v), 0.0, 0.0)
        dt_acc += 0.004 if k else 0.0
        if all(map(math.isfinite, v)):
            fx, fy, strain, comp = ref.step(v, dt_acc, 1.0)
            dt_acc = 0.0
            assert m["fx_n"] == pytest.approx(fx, rel=1e-9, abs=1e-12)
            assert m["fy_n"] == pytest.approx(fy, rel=1e-9, abs=1e-12)
            assert m["strain"] == pytest.approx(strain, rel=1e-9, abs=1e-15)
            assert m["drift_compensated"] is comp is drift
        else:
            assert "fx_n" not in m and "fy_n" not in m and "strain" not in m
            assert m["drift_compensated"] is drift
    assert ch.bad_samples == sum(not all(map(math.isfinite, v)) for v in rows)


# -- the sim backend's shafts ----------------------------------------------------------------------


def test_sim_shaft_samples_at_250_hz_in_simulated_and_real_time():
    b = SimBackend(sensors={"shaft": {"load": [0.3, 0.1], "seed": 2}})
    b.open(["a"], ["shaft"])
    got: list[BridgeSample] = []
    for dt in [0.03, 0.001, 0.0, 0.0371, 1.7, 0.03] * 5:
        b.advance(dt)
        got += b.read().sensors["shaft"]
    t = np.array([x.t for x in got])
    assert len(got) == math.floor(b.t * 250 + 1e-9)
    assert np.allclose(t, 0.004 * np.arange(1, len(t) + 1), atol=1e-9)
    ref = np.array([x.reference_n for x in got[50:]])
    assert np.allclose(ref.mean(axis=0), [0.3, 0.1], atol=0.002)
    # The same seed and steps, the same samples; another seed, others.
    for seed, same in ((2, True), (3, False)):
        b2 = SimBackend(sensors={"shaft": {"load": [0.3, 0.1], "seed": seed}})
        b2.open(["a"], ["shaft"])
        again: list[BridgeSample] = []
        for dt in [0.03, 0.001, 0.0, 0.0371, 1.7, 0.03] * 5:
            b2.advance(dt)
            again += b2.read().sensors["shaft"]
        assert ([x.volts for x in again] == [x.volts for x in got]) is same

    now = [100.0]
    rt = SimBackend(sensors={"shaft": {}}, realtime=True, clock=lambda: now[0])
    rt.open(["a"], ["shaft"])
    assert rt.hardware and rt.read().sensors["shaft"] == []
    now[0] += 0.1
    s = rt.read().sensors["shaft"]
    assert len(s) == 25 and s[-1].t == pytest.approx(0.1)
    rt.advance(5.0)  # real time: advance does nothing
    assert rt.read().sensors["shaft"] == []


def test_sim_shaft_options_are_checked():
    from smactl.daq.plugins import validate_options

    assert validate_options(SimBackend, {"sensors": {"s": {"load": "hung_weights"}}}) == []
    for bad in ({"load": "feather"}, {"colour": 1}, {"t_on_s": -1.0}):
        assert validate_options(SimBackend, {"sensors": {"s": bad}})
    with pytest.raises(Exception, match="outer_diameter_m"):
        SimBackend(sensors={"s": {"params": {"outer_diameter_m": -1.0}}}).open([], ["s"])
    with pytest.raises(Exception, match="not opened"):
        SimBackend(sensors={"ghost": {}}).open([], ["s"])
    b = SimBackend(sensors={"s": {"load": "hung_weights", "t_on_s": 1200.0}})
    b.open([], ["s"])
    b.advance(8.0)
    ref = np.array([x.reference_n for x in b.read().sensors["s"]])
    assert ref[:, 1].min() < -0.4  # 50 g then 100 g hung along -y
    assert abs(ref[:, 0]).max() < 0.05


# -- CAN: the emulator's bridge frames through the chain -------------------------------------------


def test_can_bridge_frames_through_the_chain(tmp_path):
    from smactl.daq.can import CanBackend
    from smactl.daq.emulator import DeviceEmulator

    channel = f"smactl-sens-{tmp_path.name}"
    emu = DeviceEmulator("virtual", channel, channels=1, sensors=1, period_s=0.01).start()
    backend = CanBackend(interface="virtual", channel=channel, timeout_s=0.2)
    cal = _cal(drift=False)
    ch = SensorChannel("shaft", cal)
    try:
        backend.open(["wire1"], ["shaft"])
        samples: list[BridgeSample] = []
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            samples += backend.read().sensors["shaft"]
            time.sleep(0.03)
    finally:
        backend.close()
        emu.stop()
    assert len(samples) > 100
    msgs = ch.process(samples, 0.0, 0.0)
    f = np.array([[m["fx_n"], m["fy_n"]] for m in msgs])
    v = np.array([s.volts for s in samples])
    assert np.allclose(f, cal.calibration().apply_batch(v), rtol=1e-12, atol=1e-12)
    # The emulator's levels (+-10 mV ripple, 0.5 mV DBC steps) through T.
    levels = np.array(emu.bridge_volts)
    nominal = cal.t @ (levels - cal.offsets)
    slack = np.abs(cal.t).sum(axis=1) * 0.0105
    assert np.all(np.abs(f - nominal) <= slack)
    assert all(m["drift_compensated"] is False for m in msgs)
