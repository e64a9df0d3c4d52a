"""The daemon's parts in process: config -> controller settings, reload rules, `smactl config
check`, and the loop body's safety floor (real Rust controllers, a scripted backend)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon_helpers import make_config, smactl, write_model
from smactl import _core
from smactl.config.load import load_config, validate_config
from smactl.config.problems import ConfigError
from smactl.daq.base import ActuatorSample, Sample
from smactl.loop.daemon import LoopStats, builtin_model_path, controller_settings, prepare
from smactl.loop.daemon import restart_needed as restart
from smactl.runner import ActuatorSpec, ControlLoop

ENV = {"RUNTIME_DIRECTORY": "/tmp/smactl-unit", "LOGS_DIRECTORY": "/tmp/smactl-unit-logs"}


def config(actuator: Mapping[str, object], **daemon: object):
    return validate_config({"daemon": dict(daemon), "actuator": [dict(actuator)]}, env=ENV)


def test_builtin_model_ships_and_is_valid():
    path = builtin_model_path()
    assert path is not None
    model = _core.Model.from_json(path.read_text())
    assert model.shape == (13, 13)
    prov = json.loads(path.read_text())["provenance"]
    assert prov["backend"]["name"] == "sim" and prov["identify"]["levels"] == 13


def test_settings_from_the_actuator_table(model_file):
    cfg = config(
        {
            "name": "w",
            "model": str(model_file),
            "u_min_a": 0.1,
            "u_max_a": 0.4,
            "temp_max_c": 110.0,
            "temp_margin_c": 0.0,
            "mpc": {"preset": "thesis", "n2": 4},
            "ekf": {"enabled": False, "r": 0.01},
            "pid": {"kp": -10.0},
            "correction": {"mode": "trend", "lost_window": 300},
        },
        period_s=0.01,
    )
    preset, text = controller_settings(cfg.actuator[0], 0.01, 21.0)
    s = json.loads(text)
    thesis = json.loads(_core.controller_settings("thesis"))
    assert preset == "thesis"
    assert (s["u_min_a"], s["u_max_a"], s["ts"]) == (0.1, 0.4, 0.01)
    assert s["mpc"]["u_max"] == 0.4 and s["pid"]["ts"] == 0.01  # copied into the parts
    assert s["temperature_limit_c"] == 110.0 and s["temperature_resume_c"] == 90.0
    assert s["adapt"] is False and s["ekf"]["r"] == 0.01 and s["pid"]["kp"] == -10.0
    assert s["mpc"]["n2"] == 4 and s["mpc"]["lambda"] == thesis["mpc"]["lambda"]
    assert s["bias_gain"] == thesis["bias_gain"]
    assert s["correction"]["mode"] == "trend" and s["correction"]["lost_window"] == 300
    # by default the estimate is cut 15 C under the wire's limit
    cfg = config({"name": "w", "temp_max_c": 110.0})
    s = json.loads(controller_settings(cfg.actuator[0], 0.03, 21.0)[1])
    assert (s["temperature_limit_c"], s["temperature_resume_c"]) == (95.0, 75.0)
    # a low limit keeps its release above ambient
    cfg = config({"name": "w", "temp_max_c": 40.0, "temp_margin_c": 0.0})
    s = json.loads(controller_settings(cfg.actuator[0], 0.03, 21.0)[1])
    assert s["temperature_resume_c"] == pytest.approx(30.5)


def test_prepare_names_each_bad_actuator(tmp_path, model_file):
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "smactl-model"}')
    data = {
        "actuator": [
            {"name": "a", "model": str(model_file)},
            {"name": "b", "model": str(broken)},
            {"name": "c", "mpc": {"n2": 0}},
            {"name": "d", "ekf": {"enabled": "yes"}},
            {"name": "e", "pid": {"bogus": 1.0}},
        ]
    }
    with pytest.raises(ConfigError) as info:
        prepare(validate_config(data, env=ENV))
    keys = [p.key for p in info.value.problems]
    assert keys == ["actuator[1].model", "actuator[2]", "actuator[3]", "actuator[4]"]
    text = str(info.value)
    assert "broken.json" in text and "(actuator 'b')" in text
    assert "mpc" in text and "ekf.enabled: must be a boolean" in text and "bogus" in text
    ok = prepare(validate_config({"actuator": [data["actuator"][0]]}, env=ENV))
    assert ok[0].model_bytes == model_file.read_bytes()
    assert ok[0].spec.stale_after_s == pytest.approx(0.09)


def test_what_a_reload_may_not_change(model_file):
    a = {"name": "w", "model": str(model_file)}
    base = config(a)
    assert restart(base, config({**a, "u_max_a": 0.3, "mode": "pid"})) == []
    assert restart(base, config(a, watchdog=False)) == []
    assert restart(base, config(a, period_s=0.01)) == ["daemon.period_s changed (0.03 -> 0.01)"]
    assert restart(base, config({**a, "name": "v"})) == ["actuators changed (['w'] -> ['v'])"]
    other = validate_config({"daq": {"backend": "can"}, "actuator": [a]}, env=ENV)
    assert restart(base, other) == ["[daq] changed"]


def test_config_check_command(tmp_path, model_file):
    sock, logs = Path("/tmp/smactl-unit/s.sock"), tmp_path / "logs"
    good = make_config(
        tmp_path / "good.toml",
        socket_path=sock,
        log_dir=logs,
        actuators=[{"name": "w", "model": model_file}],
    )
    r = smactl("config", "check", str(good))
    assert r.returncode == 0 and ": ok (backend sim" in r.stdout, r.stderr
    bad = make_config(
        tmp_path / "bad.toml",
        socket_path=sock,
        log_dir=logs,
        period_s=2.0,
        actuators=[{"name": "w", "model": model_file, "mpc": {"lambda": -1.0}}],
    )
    r = smactl("config", "check", str(bad))
    assert r.returncode == 1
    assert "daemon.period_s = 2.0: Input should be less than or equal to 1" in r.stderr
    fixed = bad.read_text().replace("period_s = 2.0", "period_s = 0.03")
    bad.write_text(fixed)
    r = smactl("config", "check", str(bad))
    assert r.returncode == 1 and "actuator[0]" in r.stderr and "lambda" in r.stderr, r.stderr
    assert load_config(good).actuator[0].model == model_file


def test_cli_without_a_daemon_is_one_line(tmp_path):
    r = smactl("set", "0.02", "--socket", str(tmp_path / "none.sock"))
    assert r.returncode == 3  # unreachable
    assert r.stderr.strip().count("\n") == 0 and "no daemon running" in r.stderr
    for args in (["set"], ["set", "abc"], ["traj", "ramp", "--start", "0", "--end", "0.01"]):
        r = smactl(*args, "--socket", "/tmp/x.sock")
        assert r.returncode == 2 and "error" in r.stderr, (args, r.stderr)


@given(st.lists(st.floats(0, 1e5, allow_nan=False), min_size=1, max_size=3000))
@settings(max_examples=50, deadline=None)
def test_loop_stats_match_numpy(values):
    s = LoopStats()
    for i, v in enumerate(values):
        s.add(v, 2 * v, overrun=i % 3 == 0)
    out = s.summary()
    window = np.asarray(values[-1024:])
    assert out["periods"] == len(values)
    assert out["overruns"] == len(range(0, len(values), 3))
    assert out["lateness_us"]["p99"] == pytest.approx(np.percentile(window, 99), rel=1e-12)
    assert out["step_us"]["p50"] == pytest.approx(np.percentile(2 * window, 50), rel=1e-12)
    assert out["lateness_us"]["max"] == max(values)


# -- the loop body's safety floor ----------------------------------------------------------------


class Scripted:
    """A simulated backend that replays a list of readings, one per period."""

    hardware = False

    def __init__(self, readings: Sequence[tuple[str, float]], ts: float) -> None:
        self.readings, self.ts, self.k, self.t = list(readings), ts, 0, 0.0
        self.commands: list[float] = []

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        del actuators, sensors

    def read(self) -> Sample:
        kind, strain = self.readings[min(self.k, len(self.readings) - 1)]
        t = self.t
        if kind == "missing":
            return Sample(t=t, actuators={})
        if kind == "stale":
            return Sample(t=t, actuators={"w": ActuatorSample(t=t - 0.2, strain=strain)})
        if kind == "never":
            return Sample(t=t, actuators={"w": ActuatorSample(t=-math.inf, strain=math.nan)})
        value = {"nan": math.nan, "inf": math.inf, "out": 0.5}.get(kind, strain)
        return Sample(
            t=t, actuators={"w": ActuatorSample(t=t, strain=value, current_a=0.2, voltage_v=0.5)}
        )

    def command(self, currents: Mapping[str, float]) -> None:
        self.commands.append(currents["w"])

    def advance(self, dt: float) -> None:
        self.k += 1
        self.t += dt

    def close(self) -> None:
        pass


EXPECTED = {
    "ok": "none",
    "nan": "sensor_non_finite",
    "inf": "sensor_non_finite",
    "out": "sensor_out_of_range",
    "stale": "sensor_stale",
    "missing": "sensor_missing",
    "never": "sensor_missing",
}
reading = st.tuples(st.sampled_from(sorted(EXPECTED)), st.floats(0.0, 0.045))


@pytest.fixture(scope="module")
def model_json(tmp_path_factory) -> str:
    return write_model(tmp_path_factory.mktemp("m") / "model.json").read_text()


@given(st.lists(reading, min_size=1, max_size=25), st.sampled_from(["mpc", "pid", "open-loop"]))
@settings(max_examples=60, deadline=None)
def test_every_bad_reading_means_zero_current_and_says_why(model_json, readings, mode):
    ts = 0.03
    daq = Scripted(readings, ts)
    log: list[tuple[str, dict]] = []
    loop = ControlLoop(
        daq,
        [ActuatorSpec("w", model_json, None, "default", mode)],
        ts,
        log=lambda topic, msg: log.append((topic, dict(msg))),
    )
    loop.set_setpoint("w", 0.02)
    loop.set_open_loop("w", 0.3)
    for kind, _ in readings:
        out = loop.period()["w"]
        daq.advance(ts)
        want = EXPECTED[kind]
        if want == "none":
            assert out["fault"] in ("none", "solve_failed")
            if out["fault"] == "none":
                lo = 0.3 if mode == "open-loop" else 0.15
                hi = 0.3 if mode == "open-loop" else 0.5
                assert lo <= out["command_a"] <= hi
        else:
            assert out["fault"] == want
            assert out["command_a"] == 0.0 and daq.commands[-1] == 0.0
    # one event per change of fault, each saying why
    faults = [m["fault"] for t, m in log if t == "/sma/w/state"]
    changes = sum(1 for a, b in zip(["none", *faults], faults, strict=False) if a != b)
    evs = [m for t, m in log if t == "/events" and m["code"] != "model_diverged"]
    assert len(evs) == changes
    assert all(e["message"] for e in evs)


def test_idle_means_zero_without_a_fault(model_json):
    ts = 0.03
    daq = Scripted([("ok", 0.04)], ts)
    log: list[tuple[str, dict]] = []
    loop = ControlLoop(
        daq,
        [ActuatorSpec("w", model_json, None, "default", "pid")],
        ts,
        log=lambda topic, msg: log.append((topic, dict(msg))),
    )
    loop.set_open_loop("w", math.nan)
    for mode in ("pid", "mpc", "open-loop"):
        loop.set_mode("w", mode)
        assert loop.idle("w")
        out = loop.period()["w"]
        daq.advance(ts)
        assert out["command_a"] == 0.0 and out["fault"] == "none"
    assert not [m for t, m in log if t == "/events"]


def test_update_rebuilds_only_on_change_and_keeps_the_temperature(model_json):
    ts = 0.03
    daq = Scripted([("ok", 0.04)], ts)
    spec = ActuatorSpec("w", model_json, None, "default", "pid")
    loop = ControlLoop(daq, [spec], ts)
    loop.set_setpoint("w", 0.0)  # full current: the wire heats
    for _ in range(100):
        loop.period()
        daq.advance(ts)
    t_before = loop.state["w"].last["temperature_c"]
    assert t_before > 30.0
    assert loop.update(ActuatorSpec("w", model_json, None, "default", "pid", 0.5)) is False
    assert loop.limits[0].stale_after_s == 0.5
    patch = json.dumps({"u_max_a": 0.4})
    assert loop.update(ActuatorSpec("w", model_json, patch, "default", "pid")) is True
    assert loop.mode("w") == "pid"
    out = loop.period()
    assert out["w"]["command_a"] <= 0.4
    # the estimate carried on from where it was (one period of cooling at most)
    assert abs(out["w"]["temperature_c"] - t_before) < 2.0
    with pytest.raises(_core.SmactlError):
        loop.update(ActuatorSpec("w", model_json, json.dumps({"u_max_a": -1.0})))
    assert loop.limits[0].stale_after_s == 3 * ts  # a refused update changed nothing
