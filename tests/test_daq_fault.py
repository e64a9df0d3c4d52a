"""The `fault` backend (`smactl.daq.fault`): each kind is a real change of what the wrapped backend
returns or does, on its schedule, configured and checked like any backend's options.

Most tests compare the faulted backend with an untouched twin (the same simulated wire, same
seed, same commands), so each asserts exactly the change its kind makes and nothing else.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from daemon_helpers import make_config
from smactl.config.problems import ConfigError
from smactl.daq.base import DaqBackend, DaqError, Sample
from smactl.daq.fault import FaultBackend, FaultSpec, innermost
from smactl.daq.plugins import BUILTIN, check_config, check_report, create_backend
from smactl.loop.daemon.prepare import check
from smactl.runner import ActuatorSpec, ControlLoop

TS = 0.01
NAMES = ["a", "b"]
DRIVE = {"a": 0.4, "b": 0.3}


def pair(*faults: Mapping[str, Any], **inner: Any) -> tuple[FaultBackend, FaultBackend]:
    """A faulted backend around the simulated wires and its untouched twin, both open."""
    out = FaultBackend("sim", inner, faults), FaultBackend("sim", inner)
    for b in out:
        b.open(NAMES)
    return out


def step(backends: Sequence[FaultBackend], currents: Mapping[str, float] = DRIVE) -> list[Sample]:
    """One period on each: read, command, advance; the samples read."""
    out = []
    for b in backends:
        out.append(b.read())
        b.command(currents)
        b.advance(TS)
    return out


def run(backends: Sequence[FaultBackend], n: int) -> list[list[Sample]]:
    return [step(backends) for _ in range(n)]


def test_fault_is_a_builtin_backend_and_takes_its_inners_pacing() -> None:
    assert BUILTIN["fault"] == "smactl.daq.fault:FaultBackend"
    sim = create_backend("fault", {"inner": "sim"})
    assert isinstance(sim, DaqBackend) and sim.hardware is False
    real = create_backend("fault", {"inner": "sim", "inner_options": {"realtime": True}})
    assert real.hardware is True
    nested = create_backend("fault", {"inner": "fault", "inner_options": {"inner": "sim"}})
    assert nested.hardware is False
    assert innermost("fault", {"inner": "fault", "inner_options": {"inner": "can"}})[::2] == (
        "can",
        "daq.options.inner_options.inner_options",
    )


def test_without_faults_it_is_the_inner_backend() -> None:
    f, twin = pair()
    for got, want in run([f, twin], 20):
        assert got == want


def test_stale_repeats_the_last_sample_and_its_time_stands() -> None:
    f, twin = pair({"kind": "stale", "start_s": 5 * TS, "duration_s": 5 * TS})
    rows = run([f, twin], 15)
    before = rows[4][0]
    assert all(r[0] is before for r in rows[5:10])  # the very sample again, t not moving
    assert rows[10][0] == rows[10][1]  # over: the inner backend's sample again


def test_stale_of_one_actuator_holds_its_reading_only() -> None:
    f, twin = pair({"kind": "stale", "actuator": "a", "start_s": 5 * TS})
    rows = run([f, twin], 10)
    held = rows[4][0].actuators["a"]
    for got, want in rows[5:]:
        assert got.actuators["a"] == held and got.t == want.t
        assert got.actuators["b"] == want.actuators["b"]


def test_frozen_keeps_the_values_and_moves_the_time() -> None:
    f, twin = pair({"kind": "frozen", "start_s": 5 * TS})
    rows = run([f, twin], 12)
    held = rows[4][0].actuators["a"]
    for got, want in rows[5:]:
        a, w = got.actuators["a"], want.actuators["a"]
        assert (a.strain, a.current_a, a.voltage_v) == (held.strain, held.current_a, held.voltage_v)
        assert a.t == w.t and a.strain_true == w.strain_true  # time and the truth move on
    assert rows[-1][1].actuators["a"].strain != held.strain


def test_nan_makes_every_measured_value_nan() -> None:
    f, twin = pair({"kind": "nan", "actuator": "b", "start_s": 3 * TS})
    got, want = run([f, twin], 4)[-1]
    b = got.actuators["b"]
    assert all(math.isnan(x) for x in (b.strain, b.current_a, b.voltage_v))
    assert b.t == want.actuators["b"].t and got.actuators["a"] == want.actuators["a"]


@given(every=st.integers(1, 6), n=st.integers(1, 30))
def test_spikes_come_every_nth_read_from_the_first(every: int, n: int) -> None:
    f, twin = pair({"kind": "spike", "value": 0.5, "every_n": every})
    rows = run([f, twin], n)
    spiked = [k for k, (g, w) in enumerate(rows) if g.actuators["a"] != w.actuators["a"]]
    assert spiked == list(range(0, n, every))
    for k in spiked:
        g, w = rows[k][0].actuators["a"], rows[k][1].actuators["a"]
        assert g.strain == pytest.approx(w.strain + 0.5)


def test_offset_shifts_the_strain_every_read() -> None:
    f, twin = pair({"kind": "offset"})
    for got, want in run([f, twin], 5):
        assert got.actuators["a"].strain == pytest.approx(want.actuators["a"].strain + 0.06)
        assert got.actuators["a"].current_a == want.actuators["a"].current_a


def test_a_simulated_slow_read_moves_the_wrappers_clock_only() -> None:
    f, twin = pair({"kind": "slow_read", "delay_s": 0.25, "start_s": 2 * TS, "duration_s": 3 * TS})
    c0 = f.clock()
    rows = run([f, twin], 8)
    assert all(g == w for g, w in rows)  # what it returns is the same, only late
    assert f.clock() - c0 == pytest.approx(8 * TS + 3 * 0.25)
    assert f.elapsed() == pytest.approx(8 * TS)  # the schedule runs on the backend's time


def test_a_slow_read_on_hardware_really_blocks_the_loop() -> None:
    daq = FaultBackend("sim", {"realtime": True}, [{"kind": "slow_read", "delay_s": 0.05}])
    daq.open(["w"])
    events: list[dict[str, Any]] = []
    model = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"
    spec = ActuatorSpec("w", model.read_text(), mode="open-loop", stale_after_s=0.03)

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        if topic == "/events":
            events.append(dict(msg))

    loop = ControlLoop(daq, [spec], 0.02, log=log, clock=daq.clock)
    out = loop.period()["w"]
    daq.close()
    assert out["fault"] == "daq_error" and out["command_a"] == 0.0
    (e,) = [e for e in events if e["code"] == "daq_error" and not e["actuator"]]
    assert "DAQ read failed: TimeoutError" in e["message"] and "limit 0.03 s" in e["message"]


def failing(f: FaultBackend, twin: FaultBackend, n: int, read: str, command: bool) -> None:
    """`n` periods in which `f`'s read raises (matching `read`), and its command too if
    `command`, while the twin runs as usual."""
    for _ in range(n):
        with pytest.raises(DaqError, match=read):
            f.read()
        if command:
            with pytest.raises(DaqError, match=read):
                f.command(DRIVE)
        else:
            f.command(DRIVE)
        f.advance(TS)
        step([twin])


def test_read_error_raises_and_reads_nothing() -> None:
    f, twin = pair({"kind": "read_error", "start_s": 2 * TS, "duration_s": 2 * TS})
    run([f, twin], 2)
    failing(f, twin, 2, "injected read error", command=False)
    got, want = step([f, twin])
    assert got == want


def test_command_error_raises_and_lets_zero_through_unless_told() -> None:
    f, twin = pair({"kind": "command_error", "actuator": "a"})
    with pytest.raises(DaqError, match="injected command error"):
        f.command(DRIVE)
    f.command({"a": 0.0, "b": 0.3})  # the driver's disable still works
    twin.command({"a": 0.0, "b": 0.3})
    f.advance(0.5)
    twin.advance(0.5)
    assert f.read() == twin.read()
    hard, _ = pair({"kind": "command_error", "fail_zero": True})
    with pytest.raises(DaqError):
        hard.command({"a": 0.0, "b": 0.0})


@pytest.mark.parametrize("kind,sign", [("clock_jump", 1.0), ("clock_back", -1.0)])
def test_clock_faults_move_the_backends_time(kind: str, sign: float) -> None:
    f, twin = pair({"kind": kind, "jump_s": 2.5, "start_s": 3 * TS, "duration_s": 3 * TS})
    rows = run([f, twin], 8)
    for k, (got, want) in enumerate(rows):
        dt = sign * 2.5 if 3 <= k < 6 else 0.0
        assert got.t == pytest.approx(want.t + dt)
        assert all(got.actuators[n].t == pytest.approx(want.actuators[n].t + dt) for n in NAMES)
        assert got.actuators["a"].strain == want.actuators["a"].strain


def test_a_disconnected_daq_raises_reaches_nothing_then_reconnects() -> None:
    f, twin = pair({"kind": "disconnect", "start_s": 3 * TS, "duration_s": 20 * TS})
    run([f, twin], 3)
    failing(f, twin, 20, "disconnected", command=True)
    back = f.read()
    assert math.isfinite(back.actuators["a"].strain)
    assert back.t == pytest.approx(23 * TS)  # time went on meanwhile


def test_a_disconnected_actuator_is_missing_and_gets_no_current() -> None:
    f, twin = pair({"kind": "disconnect", "actuator": "a", "start_s": 2 * TS})
    rows = run([f, twin], 30)
    assert "a" not in rows[-1][0].actuators
    assert rows[-1][0].actuators["b"] == rows[-1][1].actuators["b"]
    f.end()
    a = f.read().actuators["a"]
    assert abs(a.current_a) < 3e-3 < rows[-1][1].actuators["a"].current_a  # no current got in


@pytest.mark.parametrize("volts", [None, 9.5])
def test_an_open_heater_takes_commands_and_passes_no_current(volts: float | None) -> None:
    given = {} if volts is None else {"value": volts}
    f, twin = pair({"kind": "open_heater", "actuator": "a", **given})
    rows = run([f, twin], 300)
    got, want = rows[-1][0].actuators["a"], rows[-1][1].actuators["a"]
    assert got.current_a == 0.0 and math.isnan(got.resistance_ohm)
    assert got.voltage_v == volts if volts is not None else math.isnan(got.voltage_v)
    assert got.temperature_true_c == pytest.approx(21.0)  # no current reached the wire
    assert want.temperature_true_c > 50.0
    f.command({"a": 0.0, "b": 0.3})
    assert f.read().actuators["a"].voltage_v == 0.0  # not driven: no compliance voltage


def test_a_loose_sensor_reads_noise_around_where_it_stuck() -> None:
    f, twin = pair({"kind": "loose_sensor", "noise": 1e-4, "seed": 3, "start_s": 5 * TS})
    rows = [step([f, twin], {"a": 0.5, "b": 0.5}) for _ in range(800)]
    stuck = rows[4][0].actuators["a"].strain
    strains = [r[0].actuators["a"].strain for r in rows[5:]]
    assert statistics.fmean(strains) == pytest.approx(stuck, abs=3e-5)
    assert 0.5e-4 < statistics.stdev(strains) < 2e-4
    assert len(set(strains)) == len(strains)  # noisy: never frozen
    assert abs(rows[-1][1].actuators["a"].strain - stuck) > 0.02  # the wire itself moved


def test_resistance_scales_the_measured_voltage() -> None:
    f, twin = pair({"kind": "resistance", "value": 10.0})
    got, want = run([f, twin], 20)[-1]
    assert got.actuators["a"].voltage_v == pytest.approx(10 * want.actuators["a"].voltage_v)
    assert got.actuators["a"].resistance_ohm == pytest.approx(
        10 * want.actuators["a"].resistance_ohm
    )


def test_over_temperature_reads_the_measured_temperature() -> None:
    f, twin = pair({"kind": "over_temperature", "actuator": "b", "value": 180.0})
    got, want = run([f, twin], 3)[-1]
    assert got.actuators["b"].temperature_measured_c == 180.0
    assert got.actuators["a"] == want.actuators["a"]


def test_a_fault_only_while_its_file_exists(tmp_path: Path) -> None:
    flag = tmp_path / "stale"
    f, twin = pair({"kind": "stale", "while_exists": str(flag)})
    assert all(g == w for g, w in run([f, twin], 3))
    flag.touch()
    rows = run([f, twin], 3)
    assert rows[0][0] is rows[1][0] is rows[2][0]
    flag.unlink()
    assert all(g == w for g, w in run([f, twin], 3))
    flag.touch()  # again: it holds on to the sample of now, not of the first time
    rows = run([f, twin], 2)
    assert rows[0][0] is rows[1][0] and rows[0][0].t > 5 * TS


@given(
    windows=st.lists(
        st.tuples(st.integers(0, 40), st.one_of(st.none(), st.integers(1, 20))), max_size=4
    ),
    dts=st.lists(st.integers(1, 3), min_size=1, max_size=40),
)
def test_a_schedule_acts_exactly_in_its_windows(
    windows: list[tuple[int, int | None]], dts: list[int]
) -> None:
    # Times in whole periods (exact in binary after the sums below), steps of 1-3 periods.
    faults = [
        {"kind": "read_error", "start_s": s * TS, "duration_s": d * TS if d else None}
        for s, d in windows
    ]
    f = FaultBackend("sim", faults=faults)
    f.open(["a"])
    k = 0
    for dt in dts:
        inside = any(s <= k and (d is None or k < s + d) for s, d in windows)
        try:
            f.read()
            raised = False
        except DaqError:
            raised = True
        assert raised == inside, (k, windows)
        f.advance(dt * TS)
        k += dt


def test_faults_begin_and_end_from_code() -> None:
    f, twin = pair()
    run([f, twin], 3)
    f.begin("nan", actuator="a")
    assert f.diagnostics()["faults_active"] == ["nan"]
    assert math.isnan(step([f])[0].actuators["a"].strain)
    f.end("nan")
    assert f.diagnostics()["faults_active"] == [] and not f.faults  # nothing left to grow
    assert math.isfinite(step([f])[0].actuators["a"].strain)


def test_a_fault_on_an_actuator_not_opened_is_refused() -> None:
    f = FaultBackend("sim", faults=[{"kind": "nan", "actuator": "nope"}])
    with pytest.raises(DaqError, match="no actuator nope"):
        f.open(["a"])


def _config(tmp_path: Path, options: Mapping[str, Any], backend: str = "fault") -> Path:
    return make_config(
        tmp_path / "c.toml",
        socket_path=tmp_path / "s.sock",
        log_dir=tmp_path / "logs",
        backend=backend,
        options=options,
        actuators=[{"name": "w"}],
    )


@pytest.mark.parametrize(
    "options,key,says",
    [
        ({"faults": [{"kind": "stale", "delay_s": 1.0}]}, "daq.options.faults[0]", "delay_s"),
        ({"faults": [{"kind": "melt"}]}, "daq.options.faults[0].kind", "'stale'"),
        ({"faults": [{"kind": "nan", "bogus": 1}]}, "daq.options.faults[0].bogus", "unknown"),
        (
            {"faults": [{"kind": "read_error", "actuator": "w"}]},
            "daq.options.faults[0]",
            "whole DAQ",
        ),
        ({"faults": [{"kind": "nan", "start_s": -1}]}, "daq.options.faults[0].start_s", "greater"),
        ({"inner": "nosuch"}, "daq.options.inner", "unknown backend 'nosuch'"),
        ({"inner_options": {"seeed": 1}}, "daq.options.inner_options", "seeed = 1: unknown"),
    ],
)
def test_config_check_names_the_bad_key(
    tmp_path: Path, options: dict[str, Any], key: str, says: str
) -> None:
    path = _config(tmp_path, options)
    with pytest.raises(ConfigError) as err:
        check_config(path)
    (problem,) = err.value.problems
    assert problem.key == key and says in problem.reason, problem
    code, text = check_report(path)
    assert code == 1 and key in text


def test_a_good_config_checks_and_builds(tmp_path: Path) -> None:
    faults = [{"kind": "spike", "actuator": "w", "start_s": 1.0, "every_n": 3, "value": 0.3}]
    path = _config(tmp_path, {"inner": "sim", "inner_options": {"seed": 4}, "faults": faults})
    config = check_config(path)
    backend = create_backend(config.daq.backend, config.daq.options)
    assert isinstance(backend, FaultBackend)
    assert backend.faults[0].spec == FaultSpec(**faults[0])  # type: ignore[arg-type]
    assert check_report(path)[0] == 0


def test_the_inner_backends_files_and_bus_are_checked_as_its_own(tmp_path: Path) -> None:
    # A relative replay log is relative to the config's folder, inside a fault backend too.
    path = _config(tmp_path, {"inner": "replay", "inner_options": {"log": "run.mcap"}})
    with pytest.raises(ConfigError) as err:
        check(path)
    assert str(tmp_path / "run.mcap") in str(err.value)
    # `config check` opens the CAN bus a fault backend wraps, as it does a bare one's.
    bus = {"interface": "socketcan", "channel": "smactl-no-such-bus"}
    path = _config(tmp_path, {"inner": "can", "inner_options": bus})
    with pytest.raises(ConfigError) as err:
        check(path)
    assert any(p.key == "daq.options.inner_options" for p in err.value.problems), err.value
