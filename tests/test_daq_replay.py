"""The `replay` DAQ backend (`smactl.daq.replay`): on its own against real logs written by the
real logger (reads between samples, sensor samples, the end of the recording, the clocks, bad
options and files), and end to end: a sim daemon's recorded run drives a daemon subprocess on
the replay backend (fast and recorded speed), whose new log carries the recorded measurements
and replays bit for bit in turn (`smactl replay`)."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.writer import Writer

from daemon_helpers import (
    DaemonProc,
    make_config,
    sim_actuator,
    smactl,
    thin_config,
    write_model,
)
from daemon_logs import events, only_log, validate_all
from smactl.config.problems import ConfigError
from smactl.daq.base import DaqBackend, DaqError
from smactl.daq.plugins import PluginError, create_backend, resolve_backend, validate_options
from smactl.daq.replay import ALIGN_S, MEASURED_KEYS, ReplayBackend
from smactl.daq.sim import SimBackend
from smactl.loop.daemon import check as check_daemon_config
from smactl.mcaplog import McapLogger, read_log
from smactl.runlog import RunData
from smactl.runner import ActuatorSpec, ControlLoop

N_ROWS = 120
N_BRIDGE = 300


# -- logs written by the real logger ---------------------------------------------------------


def _write_synthetic(path: Path, with_reference: bool = False) -> dict[str, np.ndarray]:
    """A log with irregular periods (a few repeated), random measurements (some missing) and a
    250 Hz-ish sensor channel; returns what was written."""
    rng = np.random.default_rng(5)
    dt = rng.uniform(0.005, 0.05, N_ROWS)
    dt[[10, 11, 40]] = 0.0  # repeated times: the later row wins
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    rec = {"t": t, **{k: rng.uniform(-0.01, 0.06, N_ROWS) for k in MEASURED_KEYS}}
    rec["current_a"][[5, 6]] = math.nan
    tb = np.sort(rng.uniform(-0.05, float(t[-1]) + 0.02, N_BRIDGE))
    volts = rng.normal(0.0, 1.0, (N_BRIDGE, 4))
    with McapLogger(path, queue_size=1 << 16) as log:
        for i in range(N_ROWS):
            msg: dict[str, Any] = {"t": float(t[i]), "mode": "pid", "fault": "none"}
            msg.update({k: float(rec[k][i]) for k in MEASURED_KEYS})
            log.log("/sma/wire1/state", msg)
            log.log("/sma/wire1/control", {"t": float(t[i]), "command_a": 0.2})
        for j in range(N_BRIDGE):
            b: dict[str, Any] = {
                "t": float(tb[j]),
                "fx_n": math.nan,
                "fy_n": math.nan,
                "f_n": math.nan,
                "volts": volts[j].tolist(),
            }
            if with_reference:
                b["reference_n"] = [float(j), -float(j)]
            log.log("/sensor/shaft/force", b)
    rec["bridge_t"], rec["volts"] = tb, volts
    return rec


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    path = tmp_path_factory.mktemp("synthetic") / "synthetic.mcap"
    return path, _write_synthetic(path, with_reference=True)


def _latest(t_rec: np.ndarray, now: float) -> int | None:
    """The reference answer, by a plain scan: the last row recorded at or before `now`."""
    best = None
    for i, t in enumerate(t_rec.tolist()):
        if t <= now + ALIGN_S:
            best = i
    return best


@pytest.fixture(scope="module")
def closed_loop_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real closed-loop run on the simulated plant (PID, two setpoints), logged by the real
    logger through `ControlLoop`, as `smactl sim` does."""
    d = tmp_path_factory.mktemp("closed")
    model = write_model(d / "model.json").read_text()
    path = d / "run.mcap"
    sim = SimBackend(default={"preset": "flexinol_90c_thin"}, seed=7)
    sim.open(["wire1"])
    with McapLogger(path, queue_size=1 << 16, chunk_size=8 << 10) as log:  # several chunks
        loop = ControlLoop(sim, [ActuatorSpec("wire1", model, mode="pid")], 0.03, log=log.log)
        for k in range(200):
            loop.set_setpoint("wire1", 0.02 if k < 100 else 0.035)
            loop.period()
            loop.advance(0.03)
    return path


# -- the backend on its own ------------------------------------------------------------------


def test_it_is_a_daq_backend_with_options_by_name(synthetic):
    path, _ = synthetic
    assert resolve_backend("replay") is ReplayBackend
    b = create_backend("replay", {"log": str(path)})
    assert isinstance(b, DaqBackend) and isinstance(b, ReplayBackend)
    assert b.hardware is False and b.log_actuators == ["wire1"] and b.log_sensors == ["shaft"]
    assert create_backend("replay", {"log": str(path), "speed": "recorded"}).hardware is True
    assert create_backend("replay", {"log": str(path), "speed": 2.5}).hardware is True


@given(steps=st.lists(st.floats(0.0, 0.08), min_size=1, max_size=80))
def test_reads_return_the_latest_sample_at_or_before_the_time(synthetic, steps):
    """Random advances (between samples, on them, across several): every read holds the
    recorded row a plain scan finds, its time is that row's, and times never go back."""
    path, rec = synthetic
    b = ReplayBackend(path)
    b.open(["wire1"])
    now, last_t = 0.0, -math.inf
    for dt in [0.0, *steps]:
        b.advance(dt)
        now += dt
        s = b.read()
        assert s.t == now == b.t
        i = _latest(rec["t"], now)
        if i is None:
            assert "wire1" not in s.actuators
            continue
        a = s.actuators["wire1"]
        assert a.t == rec["t"][i] and a.t <= now + ALIGN_S and a.t >= last_t
        last_t = a.t
        got = tuple(getattr(a, k) for k in MEASURED_KEYS)  # each key is a sample's field
        want = tuple(float(rec[k][i]) for k in MEASURED_KEYS)
        assert all(
            x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(got, want, strict=True)
        )


@given(steps=st.lists(st.floats(0.0, 0.2), min_size=1, max_size=40))
def test_sensor_samples_come_once_each_in_order(synthetic, steps):
    path, rec = synthetic
    b = ReplayBackend(path)
    b.open(["wire1"], ["shaft"])
    now, seen = 0.0, []
    for dt in [0.0, *steps]:
        b.advance(dt)
        now += dt
        batch = b.read().sensors["shaft"]
        assert all(x.t <= now + ALIGN_S for x in batch)
        seen += batch
    want = int(np.searchsorted(rec["bridge_t"], now + ALIGN_S, "right"))
    assert [x.t for x in seen] == rec["bridge_t"][:want].tolist()  # the first read: all earlier
    assert [list(x.volts) for x in seen] == rec["volts"][:want].tolist()
    assert [x.reference_n for x in seen[:3]] == [(0.0, -0.0), (1.0, -1.0), (2.0, -2.0)][:want]


def test_start_s_and_the_name_mappings(synthetic):
    path, rec = synthetic
    start = float(rec["t"][50])
    b = ReplayBackend(path, start_s=start, actuators={"left": "wire1"}, sensors={"s": "shaft"})
    b.open(["left"], ["s"])
    s = b.read()
    assert s.actuators["left"].strain == rec["strain"][50]
    assert s.actuators["left"].t == 0.0
    assert s.sensors["s"] == []  # sensor samples from start_s on, none exactly at it
    b.advance(float(rec["t"][60]) - start)
    s = b.read()
    assert s.actuators["left"].strain == rec["strain"][60]
    tb = rec["bridge_t"]
    want = tb[(tb >= start) & (tb <= rec["t"][60])] - start
    assert len(want) > 5 and [x.t for x in s.sensors["s"]] == want.tolist()
    assert b.end_s == pytest.approx(max(rec["t"][-1], rec["bridge_t"][-1]) - start)
    with pytest.raises(DaqError, match=r"start_s = 100 is past the end of the recording"):
        ReplayBackend(path, start_s=100.0)


def test_unknown_names_are_refused_naming_what_the_log_has(synthetic):
    path, _ = synthetic
    with pytest.raises(DaqError, match=r"actuator 'wire2' is not in .*the log has \['wire1'\]"):
        ReplayBackend(path).open(["wire2"])
    with pytest.raises(DaqError, match=r"'nope' \(mapped from 'a'\) is not in .*\['wire1'\]"):
        ReplayBackend(path, actuators={"a": "nope"}).open(["a"])
    with pytest.raises(DaqError, match=r"sensor channel 'tip' is not in .*\['shaft'\]"):
        ReplayBackend(path).open(["wire1"], ["tip"])
    with pytest.raises(DaqError, match=r"mapping names \['ghost'\], which are not opened"):
        ReplayBackend(path, actuators={"ghost": "wire1"}).open(["wire1"])


def test_commands_are_recorded_not_obeyed(synthetic):
    """Open-loop data replay: whatever is commanded, the recorded strain comes back."""
    path, _ = synthetic
    strains = []
    for current in (0.0, 0.5):
        b = ReplayBackend(path)
        b.open(["wire1"])
        got = []
        for _ in range(30):
            b.command({"wire1": current})
            got.append(b.read().actuators["wire1"].strain)
            b.advance(0.03)
        assert b.commands == {"wire1": current}
        strains.append(got)
        with pytest.raises(DaqError, match=r"unknown actuator\(s\) \['x'\]"):
            b.command({"x": 0.1})
        b.close()
        b.close()
        assert b.commands == {"wire1": 0.0}
        with pytest.raises(DaqError, match="closed, not open"):
            b.read()
    assert strains[0] == strains[1] and len(set(strains[0])) > 10
    with pytest.raises(DaqError, match="not open"):
        ReplayBackend(path).read()
    b = ReplayBackend(path)
    b.open(["wire1"])
    with pytest.raises(DaqError, match="open\\(\\) called on a backend that is open"):
        b.open(["wire1"])
    with pytest.raises(ValueError, match="finite dt >= 0"):
        b.advance(-0.1)


def test_the_end_of_the_recording_stale_then_error(closed_loop_log):
    """`stale`: the last reading ages and the loop's stale check zeroes the current, the loop
    running on; `error`: read() raises, every actuator at zero current with `daq_error`."""
    model = write_model(closed_loop_log.parent / "m2.json").read_text()
    rec = RunData.from_mcap(closed_loop_log).actuator("wire1")
    end = float(rec.t[-1])
    for at_end, fault in (("stale", "sensor_stale"), ("error", "daq_error")):
        b = ReplayBackend(closed_loop_log, at_end=at_end)
        b.open(["wire1"])
        assert b.end_s == end
        loop = ControlLoop(b, [ActuatorSpec("wire1", model, mode="pid")], 0.03)
        out = []
        for _ in range(len(rec) + 10):
            loop.set_setpoint("wire1", 0.03)
            out.append(loop.period()["wire1"])
            loop.advance(0.03)
        strain = [o["strain"] for o in out[: len(rec)]]
        assert strain == rec.state["strain"].tolist()
        assert all(o["fault"] == "none" for o in out[: len(rec)])
        assert out[-1]["fault"] == fault and out[-1]["command_a"] == 0.0
        assert b.ended and b.diagnostics()["ended"] is True
        if at_end == "stale":  # 3 periods past the last sample: stale (limit 3 * ts)
            first = next(i for i, o in enumerate(out) if o["fault"] != "none")
            assert first - (len(rec) - 1) in (3, 4)
            assert loop.daq_ok
        else:
            assert out[len(rec)]["fault"] == "daq_error" and not loop.daq_ok
            assert f"recording ended at t = {end:.3f} s" in loop.daq_error
    b = ReplayBackend(closed_loop_log, at_end="error")
    b.open(["wire1"])
    b.advance(end + 1.0)
    with pytest.raises(DaqError, match=rf"recording ended at t = {end:.3f} s of .*run.mcap"):
        b.read()


def test_recorded_speed_follows_the_wall_clock(closed_loop_log):
    """speed = recorded (and x4): the sample read is the one due at the elapsed wall time,
    bounded by real monotonic clock readings on either side; advance() does nothing."""
    rec = RunData.from_mcap(closed_loop_log).actuator("wire1")
    t_rec, strain_true = rec.t, rec.state["strain_true"].tolist()
    for speed, rate in (("recorded", 1.0), (4.0, 4.0)):
        b = ReplayBackend(closed_loop_log, speed=speed)
        m0 = time.monotonic()
        b.open(["wire1"])
        m1 = time.monotonic()
        for _ in range(5):
            time.sleep(0.07)
            b.advance(10.0)  # ignored on the wall clock
            m2 = time.monotonic()
            s = b.read()
            m3 = time.monotonic()
            assert (m2 - m1) * rate <= s.t <= (m3 - m0) * rate
            i = strain_true.index(s.actuators["wire1"].strain_true)
            assert _latest(t_rec, (m2 - m1) * rate) <= i <= _latest(t_rec, (m3 - m0) * rate)


def test_a_log_cut_short_replays_its_surviving_prefix(closed_loop_log, tmp_path):
    full = RunData.from_mcap(closed_loop_log).actuator("wire1")
    cut = tmp_path / "cut.mcap"
    data = closed_loop_log.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    b = ReplayBackend(cut)
    assert not b.run.recovered.complete
    b.open(["wire1"])
    n = int(np.searchsorted(full.t, b.end_s, "right"))
    assert 0 < n < len(full)
    got = []
    for _ in range(n):
        got.append(b.read().actuators["wire1"].strain)
        b.advance(0.03)
    assert got == full.state["strain"][:n].tolist()


def _foreign_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/camera/image", "json", sid)
        w.add_message(cid, log_time=1, data=b'{"t": 0}', publish_time=1)
        w.finish()
    return path


def test_files_that_are_not_smactl_logs_are_refused(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    foreign = _foreign_mcap(tmp_path / "camera.mcap")
    cases = [
        (tmp_path / "missing.mcap", r"no such file: .*missing\.mcap"),
        (tmp_path, r"is a directory"),
        (text, r"notes\.txt is not an MCAP file \(it starts with b'hello\\n'\)"),
        (empty, r"empty\.mcap is not an MCAP file"),
        (foreign, r"camera\.mcap is not a smactl run log: no /sma/NAME/state .*/camera/image"),
    ]
    for path, msg in cases:
        with pytest.raises(DaqError, match=msg):
            ReplayBackend(path)
        # through the plugin layer: the option's validator (or the constructor) says the same
        with pytest.raises(PluginError, match=msg):
            create_backend("replay", {"log": str(path)})


@pytest.mark.parametrize(
    ("options", "key", "reason"),
    [
        ({}, "daq.options.log", "required key is missing"),
        ({"log": "/nonexistent/x.mcap"}, "daq.options.log", "no such file"),
        ({"log": "LOG", "speed": "slow"}, "daq.options.speed", 'must be "recorded", "fast"'),
        ({"log": "LOG", "speed": -1.0}, "daq.options.speed", "finite number > 0"),
        ({"log": "LOG", "speed": math.inf}, "daq.options.speed", "finite number > 0"),
        ({"log": "LOG", "speed": True}, "daq.options.speed", "finite number > 0"),
        ({"log": "LOG", "at_end": "loop"}, "daq.options.at_end", "'stale' or 'error'"),
        ({"log": "LOG", "start_s": -1}, "daq.options.start_s", "greater than or equal to 0"),
        ({"log": "LOG", "actuators": {"a": 1}}, "daq.options.actuators.a", "valid string"),
        ({"log": "LOG", "lop": True}, "daq.options.lop", "unknown key (allowed: log, speed"),
    ],
)
def test_bad_options_name_the_key(synthetic, options, key, reason):
    path, _ = synthetic
    opts = {k: (str(path) if v == "LOG" else v) for k, v in options.items()}
    problems = validate_options(ReplayBackend, opts)
    assert len(problems) == 1, problems
    assert problems[0].key == key and reason in problems[0].reason, problems[0]


def test_config_check_names_the_bad_log(tmp_path, model_file):
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=tmp_path / "s.sock",
        log_dir=tmp_path / "logs",
        actuators=[sim_actuator(model_file)],
        backend="replay",
        options={"log": str(tmp_path / "gone.mcap"), "speed": "fast"},
    )
    with pytest.raises(ConfigError, match=r"daq\.options\.log.*no such file: .*gone\.mcap"):
        check_daemon_config(cfg)
    r = smactl("config", "check", str(cfg))
    assert r.returncode != 0 and "daq.options.log" in r.stderr + r.stdout, r


# -- end to end: the daemon on a recorded run ------------------------------------------------


@pytest.fixture(scope="module")
def runtime_dir() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="smactl-r-", dir="/tmp"))  # AF_UNIX paths <= 107 bytes
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="module")
def daemon_log(tmp_path_factory: pytest.TempPathFactory, runtime_dir: Path) -> Path:
    """A real `smactl run` on the sim backend: PID at 3 %, then a step trajectory through the
    CLI, stopped by SIGTERM after 4 s of loop time."""
    d = tmp_path_factory.mktemp("recorded")
    model = write_model(d / "model.json")
    sock = runtime_dir / "rec.sock"
    cfg = thin_config(d / "rec.toml", sock, d / "logs", sim_actuator(model), period_s=0.03)
    proc = DaemonProc(cfg, sock)
    try:
        proc.wait_ready()
        proc.wait_until(1.0)
        r = proc.cli("traj", "step", "--levels", "0.02,0.035", "--dwell", "1.2")
        assert r.returncode == 0, r.stderr
        proc.wait_until(4.0)
        assert proc.stop() == 0, proc.stderr
    finally:
        proc.kill()
    return only_log(d / "logs")


def _rows(path: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]], Any]:
    log = read_log(path)  # the mcap library's stream reader
    assert log.complete, log.error
    validate_all(log)
    return log.topic("/sma/wire1/state"), log.topic("/sma/wire1/control"), log


def _same(a: Any, b: Any) -> bool:
    return a == b or (a is None and b is None)


def _replay_config(
    tmp_path: Path, sock: Path, actuator: dict[str, Any], log: Path, **options: Any
) -> Path:
    """`tmp_path/replay.toml`: a daemon of one actuator on the replay backend of `log` (with
    `options`), logging to `tmp_path/logs`."""
    return make_config(
        tmp_path / "replay.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        actuators=[actuator],
        backend="replay",
        options={"log": str(log), **options},
        period_s=0.03,
    )


def _replay_cli(path: Path) -> subprocess.CompletedProcess[str]:
    return smactl("replay", str(path), timeout=120)


def test_replay_backend_drives_the_daemon_through_a_recorded_run(
    tmp_path, runtime_dir, model_file, daemon_log
):
    """Fast speed: the new daemon (MPC at another setpoint) reads the recording at its own
    periods; its log holds the recorded measurements at the same times, its commands are its
    own, `smactl replay` finds it bit-exact, and the new log is itself a replayable source."""
    rec_state, rec_control, _ = _rows(daemon_log)
    rec_t = np.array([s["t"] for s in rec_state])
    sock = runtime_dir / "fast.sock"
    cfg = _replay_config(
        tmp_path,
        sock,
        sim_actuator(model_file, mode="mpc", setpoint=0.025),
        daemon_log,
        speed="fast",
    )
    d = DaemonProc(cfg, sock)
    try:
        st0 = d.wait_ready()
        assert st0["backend"] == "replay" and st0["hardware"] is False
        st = d.wait_until(3.0)
        assert st["daq"]["diagnostics"]["log"] == str(daemon_log)
        assert st["actuators"]["wire1"]["fault"] == "none"
        assert d.stop() == 0, d.stderr
    finally:
        d.kill()
    new_log = only_log(tmp_path / "logs")
    state, control, log = _rows(new_log)
    assert log.metadata["run"]["backend"] == "replay"
    assert len(state) > 80
    exact = 0
    for s in state:
        j = _latest(rec_t, s["t"])
        assert j is not None, s["t"]
        r = rec_state[j]
        for k in ("strain", "current_a", "voltage_v", "resistance_ohm", "strain_true"):
            assert _same(s[k], r[k]), (s["t"], k, s[k], r[k])
        assert _same(s["temperature_true_c"], r["temperature_true_c"])
        if abs(r["t"] - s["t"]) <= ALIGN_S:
            exact += 1
        else:  # only where the recording skipped periods (an overrun) is the reading older
            assert rec_t[j + 1] - rec_t[j] > 1.5 * 0.03, (s["t"], rec_t[j : j + 2])
    assert exact >= 0.5 * len(state)
    strains = [s["strain"] for s in state]
    assert max(strains) - min(strains) > 0.005  # the recording moved
    # its own decisions (MPC at 2.5 %), not the recorded PID's: open-loop data replay
    assert {s["mode"] for s in state} == {"mpc"}
    commands = [c["command_a"] for c in control[:-1]]
    recorded = [rec_control[_latest(rec_t, s["t"])]["command_a"] for s in state[:-1]]
    assert sum(a != b for a, b in zip(commands, recorded, strict=True)) > 0.5 * len(commands)
    assert control[-1]["command_a"] == 0.0  # SIGTERM: zero current

    r = _replay_cli(new_log)
    assert r.returncode == 0 and "bit for bit" in r.stdout, r.stdout + r.stderr

    # ... and the new log replays in turn: as a source it gives back the same measurements
    b = ReplayBackend(new_log)
    b.open(["wire1"])
    t_prev = 0.0
    for s in state:
        b.advance(s["t"] - t_prev)
        t_prev = s["t"]
        assert _same(b.read().actuators["wire1"].strain_true, s["strain_true"])


def test_replay_backend_at_recorded_speed_to_the_end(tmp_path, runtime_dir, model_file, daemon_log):
    """Recorded speed from 1 s before the recording's end: samples come at their recorded
    times on the wall clock; past the end the readings go stale and the actuator is safe at
    zero current while the daemon keeps running; the new log replays bit for bit."""
    rec_state, _, _ = _rows(daemon_log)
    rec_t = np.array([s["t"] for s in rec_state])
    start = float(rec_t[-1]) - 1.0
    gap = float(np.max(np.diff(rec_t)))
    by_truth = {s["strain_true"]: j for j, s in enumerate(rec_state)}
    sock = runtime_dir / "rec-speed.sock"
    cfg = _replay_config(
        tmp_path, sock, sim_actuator(model_file), daemon_log, speed="recorded", start_s=start
    )
    d = DaemonProc(cfg, sock)
    try:
        assert d.wait_ready()["hardware"] is True
        st = d.wait_until(1.5)
        assert st["actuators"]["wire1"]["fault"] == "sensor_stale"
        assert st["daq"]["diagnostics"]["ended"] is True
        assert d.stop() == 0, d.stderr
    finally:
        d.kill()
    new_log = only_log(tmp_path / "logs")
    state, control, log = _rows(new_log)
    end = float(rec_t[-1]) - start
    live = [s for s in state if s["fault"] == "none"]
    assert len(live) >= 15
    matched, leads = [], []
    for s in live:
        j = by_truth[s["strain_true"]]  # strain_true is continuous: it names the row
        matched.append(j)
        assert _same(s["strain"], rec_state[j]["strain"])
        assert _same(s["current_a"], rec_state[j]["current_a"])
        if j < len(rec_state) - 1:
            # The loop's time is backend time less d (the backend time of the first read),
            # and the sample read is the last one due: (t_rec - start_s) - t in (d - gap, d].
            leads.append((rec_t[j] - start) - s["t"])
        else:  # the last sample: live until it is older than the stale limit (3 periods)
            assert s["t"] - end <= 0.09 + 0.5, s["t"]
    assert max(leads) - min(leads) <= gap + ALIGN_S, (min(leads), max(leads))
    assert -gap < min(leads) and max(leads) <= 0.5  # d: a few ms after open()
    assert matched == sorted(matched) and len(set(matched)) >= 0.8 * len(matched)
    stale = [i for i, s in enumerate(state) if s["fault"] == "sensor_stale"]
    assert stale and state[stale[0]]["t"] > end - 0.2
    assert all(control[i]["command_a"] == 0.0 for i in stale)
    assert events(log, "sensor_stale", "wire1")
    assert not events(log, "daq_error")

    r = _replay_cli(new_log)
    assert r.returncode == 0 and "bit for bit" in r.stdout, r.stdout + r.stderr
    assert 'backend = "replay"' in log.attachments["config.toml"].decode()


def test_the_documented_example_config_is_valid(synthetic):
    """The `[daq.options]` of docs/replay.md, with its log path pointed at a real log."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "replay.md").read_text()
    section = doc.split("## The `replay` DAQ backend", 1)[1]
    block = re.search(r"```toml\n(.*?)```", section, re.S)
    assert block is not None
    data = tomllib.loads(block.group(1))
    assert data["daq"]["backend"] == "replay"
    opts = dict(data["daq"]["options"], log=str(synthetic[0]))
    assert validate_options(ReplayBackend, opts) == []
    b = create_backend("replay", opts)
    b.open(["wire1"], ["shaft"])
    assert "wire1" in b.read().actuators
