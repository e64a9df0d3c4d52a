"""The daemon with a third-party backend from this test module (`test_daemon_plugins:FaultyToy`,
imported by the daemon subprocess through PYTHONPATH): several actuators with their own models
and limits, and the safety floor of SPEC section 7 (non-finite, out-of-range, stale and missing
readings, a failing DAQ, the temperature limit), each fault confined to its actuator, and the
watchdog silent while the DAQ fails."""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from daemon_helpers import DaemonProc, NotifyListener, make_config
from daemon_logs import attachments, events, only_log, validate_all
from smactl.daq.base import ActuatorSample, DaqError, Sample
from smactl.mcaplog import read_log
from smactl.runner import FAULT_CODES

#: (start, end, actuator or "*", what) in backend seconds.
SCRIPT: list[tuple[float, float, str, str]] = [
    (1.0, 1.5, "bad", "nan"),
    (2.0, 2.5, "bad", "out_of_range"),
    (3.0, 3.5, "bad", "stale"),
    (4.0, 4.5, "bad", "missing"),
    (5.0, 5.5, "*", "daq_error"),
]
END_S = 6.3


class FaultyToy:
    """A simulated backend whose strain follows the current (first order, cold 0.045, less when
    heated), with faults on a schedule (`script`: [start, end, actuator or "*", what])."""

    hardware = False

    def __init__(self, script: Sequence[Sequence[Any]] = (), tau_s: float = 0.3) -> None:
        self.script = [(float(a), float(b), str(n), str(w)) for a, b, n, w in script]
        self.tau_s = tau_s
        self.t = 0.0
        self.strain: dict[str, float] = {}
        self.current: dict[str, float] = {}
        self.frozen: dict[str, ActuatorSample] = {}

    def _fault(self, name: str) -> str | None:
        for a, b, who, what in self.script:
            if a <= self.t < b and who in (name, "*"):
                return what
        return None

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        self.strain = dict.fromkeys(actuators, 0.045)
        self.current = dict.fromkeys(actuators, 0.0)

    def read(self) -> Sample:
        if any(self._fault(n) == "daq_error" for n in self.strain):
            raise DaqError("toy: the bus is down")
        out: dict[str, ActuatorSample] = {}
        for name, s in self.strain.items():
            fault = self._fault(name)
            sample = ActuatorSample(
                t=self.t, strain=s, current_a=self.current[name], voltage_v=2.0 * self.current[name]
            )
            if fault == "nan":
                sample = ActuatorSample(t=self.t, strain=math.nan)
            elif fault == "out_of_range":
                sample = ActuatorSample(t=self.t, strain=0.5)
            elif fault == "stale":
                sample = self.frozen.setdefault(name, sample)
            elif fault == "missing":
                continue
            if fault != "stale":
                self.frozen.pop(name, None)
            out[name] = sample
        return Sample(t=self.t, actuators=out)

    def command(self, currents: Mapping[str, float]) -> None:
        self.current.update(currents)

    def advance(self, dt: float) -> None:
        a = math.exp(-dt / self.tau_s)
        for n, s in self.strain.items():
            target = 0.045 - 0.1 * self.current[n] if self.current[n] > 0 else 0.045
            self.strain[n] = target + (s - target) * a
        self.t += dt

    def close(self) -> None:
        self.current = dict.fromkeys(self.current, 0.0)


def _in(t: float, a: float, b: float, slack: float) -> bool:
    return a + slack <= t < b


def test_faults_are_confined_to_their_actuator_and_say_why(tmp_path: Path, sockdir, model_file):
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    period = 0.02
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=logs,
        backend="test_daemon_plugins:FaultyToy",
        options={"script": [list(x) for x in SCRIPT]},
        period_s=period,
        # Each fault's own events and zero current, then its end: clearing themselves (a
        # simulated backend may); latching is test_latch's and test_daemon_latch's.
        self_clearing_faults=list(FAULT_CODES),
        actuators=[
            {"name": "good", "model": model_file, "mode": "pid", "setpoint": 0.03},
            # no model file: the built-in one; its own limits
            {"name": "bad", "mode": "pid", "setpoint": 0.025, "u_max_a": 0.4},
            {
                "name": "hot",
                "model": model_file,
                "mode": "pid",
                "setpoint": 0.0,
                # the estimate is cut temp_margin_c (15 C) below temp_max_c: at 40 C
                "temp_max_c": 55.0,
            },
        ],
    )
    listener = NotifyListener(sockdir / "notify")
    d = DaemonProc(cfg, sock, env={"NOTIFY_SOCKET": str(listener.path), "WATCHDOG_USEC": "200000"})
    try:
        d.wait_ready()
        st = d.wait_until(END_S)
        assert st["actuators"]["good"]["fault"] == "none"
        assert st["actuators"]["hot"]["fault"] == "over_temperature"
        assert d.stop(signal.SIGTERM) == 0
    finally:
        d.kill()
        listener.close()

    path = only_log(logs)
    log = read_log(path)
    assert log.complete
    validate_all(log)
    assert log.metadata["run"]["backend"] == "test_daemon_plugins:FaultyToy"
    att = dict(attachments(path))
    assert att["model/good.json"] == model_file.read_bytes()
    assert att["model/bad.json"] != att["model/good.json"]  # the built-in model

    def commands(name: str) -> list[tuple[float, float]]:
        return [(c["t"], c["command_a"]) for c in log.topic(f"/sma/{name}/control")][:-1]

    stale_slack = 3 * period + 2 * period  # detected once older than stale_timeout_s
    for t, u in commands("bad"):
        faulted = any(
            _in(t, a, b, stale_slack if what == "stale" else 0.0) for a, b, _, what in SCRIPT
        )
        clear = not any(a - 1e-9 <= t < b + 2 * period for a, b, _, _ in SCRIPT)
        if faulted:
            assert u == 0.0, (t, u)
        elif clear and t > 0.1:
            assert 0.15 <= u <= 0.4, (t, u)  # its own u_max_a
    for t, u in commands("good"):
        if _in(t, 5.0, 5.5, 0.0):
            assert u == 0.0, (t, u)  # the whole DAQ failed
        elif not 4.98 <= t < 5.55:
            assert 0.15 <= u <= 0.5, (t, u)  # untouched by the other actuator's faults

    codes = [e["code"] for e in events(log, actuator="bad")]
    assert codes == [
        "sensor_non_finite",
        "fault_cleared",
        "sensor_out_of_range",
        "fault_cleared",
        "sensor_stale",
        "fault_cleared",
        "sensor_missing",
        "fault_cleared",
        "daq_error",
        "fault_cleared",
    ], codes
    msgs = {e["code"]: e["message"] for e in events(log, actuator="bad")}
    assert "strain reads nan" in msgs["sensor_non_finite"]
    assert "strain 0.5 outside the valid range" in msgs["sensor_out_of_range"]
    assert "s old (limit 0.06 s)" in msgs["sensor_stale"]
    assert "toy: the bus is down" in msgs["daq_error"]
    assert [e["code"] for e in events(log, actuator="good")] == ["daq_error", "fault_cleared"]
    # one DAQ event when it fails, one when it is back: not one per period
    # the DAQ's own + one per actuator ("hot" may be cut for its temperature then: that wins)
    assert len([e for e in events(log, "daq_error") if e["actuator"] != "hot"]) == 3
    assert len(events(log, "daq_recovered")) == 1
    # the temperature limit: cut, with the estimate in the message, and the current stays off
    (hot,) = events(log, "over_temperature", "hot")
    assert "limit 40 C" in hot["message"]
    hot_state = log.topic("/sma/hot/state")
    cut = next(i for i, s in enumerate(hot_state) if s["fault"] == "over_temperature")
    assert 40.0 < hot_state[cut]["temperature_c"] < 41.0
    hot_control = log.topic("/sma/hot/control")
    assert all(
        c["command_a"] == 0.0
        for s, c in zip(hot_state, hot_control, strict=True)
        if s["fault"] == "over_temperature"
    )

    # health: unhealthy while the DAQ failed; no WATCHDOG=1 from then until healthy again
    (bad_health,) = events(log, "unhealthy")
    assert "toy: the bus is down" in bad_health["message"]
    assert len(events(log, "healthy")) == 1
    lines = listener.lines()
    i = next(k for k, m in enumerate(lines) if m.startswith("STATUS=unhealthy"))
    j = next(
        k
        for k, m in enumerate(lines[i + 1 :], i + 1)
        if m.startswith("STATUS=") and not m.startswith("STATUS=unhealthy")
    )
    assert "WATCHDOG=1" in lines[:i] and "WATCHDOG=1" in lines[j:]
    assert "WATCHDOG=1" not in lines[i:j]
    t_i, t_j = listener.messages[i][0], listener.messages[j][0]
    assert 0.3 < t_j - t_i < 1.5  # about the 0.5 s the DAQ was down


def test_plugin_errors_stop_the_start_with_one_line(tmp_path: Path, sockdir, model_file):
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    for backend, options, why in [
        ("test_daemon_plugins:Nope", {}, "has no attribute 'Nope'"),
        ("test_daemon_plugins:FaultyToy", {"bogus": 1}, "unexpected keyword argument 'bogus'"),
        ("no_such_module_xyz:Rig", {}, "cannot import module 'no_such_module_xyz'"),
    ]:
        cfg = make_config(
            tmp_path / "c.toml",
            socket_path=sock,
            log_dir=logs,
            backend=backend,
            options=options,
            actuators=[{"name": "w", "model": model_file}],
        )
        d = DaemonProc(cfg, sock)
        assert d.wait() == 1
        err = [line for line in d.stderr.splitlines() if line.startswith("smactl: error:")]
        assert len(err) == 1 and why in err[0], d.stderr
        assert not sock.exists()
    assert not list(logs.glob("*.mcap"))  # nothing was started


def test_a_second_daemon_on_the_same_socket_refuses_to_start(tmp_path: Path, sockdir, model_file):
    sock = sockdir / "s.sock"
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        backend="test_daemon_plugins:FaultyToy",
        actuators=[{"name": "w", "model": model_file, "mode": "pid", "setpoint": 0.03}],
    )
    first = DaemonProc(cfg, sock)
    try:
        first.wait_ready()
        second = DaemonProc(cfg, sock)
        assert second.wait() == 1
        assert "another smactl daemon is listening" in second.stderr
        time.sleep(0.2)
        assert first.status()["healthy"]  # untouched
        assert first.stop() == 0
    finally:
        first.kill()
    assert len(list((tmp_path / "logs").glob("*.mcap"))) == 1  # the refused one left none
