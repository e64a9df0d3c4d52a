"""Latched faults in the daemon (issue 17, must 2 / hole 14), end to end: a real daemon process on
a hardware-like backend (the fault backend around the simulated wire in real time, its readings
stale while a file exists), the real CLI and socket. A fault stays latched when its cause goes,
survives a `kill -9`, is cleared only by `smactl clear` (refused while the cause is there; logged
with the peer's uid and the reason), and self-clearing faults are refused on hardware."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

from daemon_helpers import DaemonProc, make_config, sim_actuator
from smactl.mcaplog import read_log
from smactl.replay import replay

PERIOD = 0.02


def _config(tmp_path: Path, sock: Path, model_file: Path, **daemon: Any) -> Path:
    ctl = tmp_path / "ctl"
    ctl.mkdir(exist_ok=True)
    return make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        backend="fault",
        options={
            "inner": "sim",
            "inner_options": {"realtime": True, "default": {"preset": "flexinol_90c_thin"}},
            "faults": [{"kind": "stale", "while_exists": str(ctl / "stale")}],
        },
        actuators=[sim_actuator(model_file, mode="pid", setpoint=0.03)],
        period_s=PERIOD,
        state_dir=tmp_path / "state",
        **daemon,
    )


def _wait(d: DaemonProc, ok: Any, timeout: float = 30.0) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = d.status()
        if st is not None and ok(st["actuators"]["wire1"]):
            return st
        time.sleep(0.05)
    raise AssertionError(f"not reached: {d.status()}")


def test_a_fault_latches_survives_a_kill_and_is_cleared_by_a_person(
    tmp_path: Path, sockdir: Path, model_file: Path
) -> None:
    sock = sockdir / "l.sock"
    cfg = _config(tmp_path, sock, model_file)
    stale = tmp_path / "ctl" / "stale"
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        _wait(d, lambda a: a["command_a"] > 0.0)
        nothing = d.cli("clear", "wire1", "--reason", "nothing yet")
        assert nothing.returncode == 4 and "nothing latched" in nothing.stderr  # refused
        stale.touch()
        _wait(d, lambda a: a["fault"] == "sensor_stale")
        # (each clear gets its own decision: the one before is still in `status`)
        refused = d.cli("clear", "wire1", "--reason", "too soon")
        assert refused.returncode == 4 and "cause is still present" in refused.stderr
        stale.unlink()
        # The loop's time is the readings' and stood still while they were stale: wait for
        # fresh ones, then for more than two log flushes (log_flush_s 0.5 s), so that what is
        # asserted below of the killed run's log (both refusals) was flushed before the kill.
        back = d.wait_until(d.status()["t"] + 1e-6)["t"]
        st = d.wait_until(back + 1.2)
        act = st["actuators"]["wire1"]
        assert act["fault"] == "sensor_stale" and act["command_a"] == 0.0  # latched
        assert act["latch"]["code"] == "sensor_stale" and "smactl clear" in act["latch"]["clear"]
        saved = json.loads((tmp_path / "state" / "latches.json").read_text())
        assert saved["latches"]["wire1"]["code"] == "sensor_stale"
        d.proc.send_signal(signal.SIGKILL)  # a crash: the latch must not be forgotten
        _, journal = d.proc.communicate()
    finally:
        d.kill()
    # The journal (stderr under systemd): a line per fault and per accepted command.
    assert "smactl: fault sensor_stale on wire1: safe state (zero current)" in journal, journal
    assert journal.count("smactl: command clear: ") == 2, journal
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        st = d.wait_until(d.status()["t"] + 0.3)
        act = st["actuators"]["wire1"]
        assert act["fault"] == "sensor_stale" and act["command_a"] == 0.0  # still held
        ok = d.cli("clear", "wire1", "--reason", "wire checked, sensor reseated")
        assert ok.returncode == 0, ok.stderr
        act = _wait(d, lambda a: a["fault"] == "none")["actuators"]["wire1"]
        assert act["latch"] is None and act["idle"] and act["command_a"] == 0.0
        assert d.cli("set", "0.03").returncode == 0
        _wait(d, lambda a: a["command_a"] > 0.0)
        assert d.stop() == 0
    finally:
        d.kill()
    assert 'smactl: command set: {"cmd": "set"' in d.stderr, d.stderr
    assert "command status" not in d.stderr  # queries are not journaled
    first, second = sorted((tmp_path / "logs").glob("*.mcap"))
    events = read_log(second).topic("/events")
    assert any(e["code"] == "latch_restored" for e in events)
    (cleared,) = [e for e in events if e["code"] == "fault_latch_cleared"]
    assert "wire checked, sensor reseated" in cleared["message"]
    assert cleared["uid"] == os.getuid()
    # After the clear the current ramps up over clear_ramp_s (1 s) from the first driven period,
    # and the restart and the ramp are in the log: the run replays bit for bit across the clear.
    state = read_log(second).topic("/sma/wire1/state")
    (restart,) = [m for m in state if m.get("reset_c") is not None]
    capped = [m for m in state if m.get("current_cap_a") is not None]
    assert capped and capped[0]["t"] >= restart["t"]
    commands = {m["t"]: m["command_a"] for m in read_log(second).topic("/sma/wire1/control")}
    assert all(commands[m["t"]] <= m["current_cap_a"] for m in capped)
    assert max(m["current_cap_a"] for m in capped) < 0.5
    result = replay(second)
    assert result.bit_exact, result.message()
    # The first run was killed: what it flushed before still reads (the refusal among it).
    nothing, refused = [e for e in read_log(first).topic("/events") if e["code"] == "clear_refused"]
    assert "nothing yet" in nothing["message"] and "nothing latched" in nothing["message"]
    assert "too soon" in refused["message"] and "still present" in refused["message"]
    assert refused["uid"] == os.getuid()


def test_self_clearing_faults_are_refused_on_hardware(
    tmp_path: Path, sockdir: Path, model_file: Path
) -> None:
    sock = sockdir / "h.sock"
    cfg = _config(tmp_path, sock, model_file, self_clearing_faults=["sensor_stale"])
    d = DaemonProc(cfg, sock)
    code = d.wait(timeout=60)
    assert code == 1
    assert "self_clearing_faults" in d.stderr and "simulated backends only" in d.stderr


def test_a_state_file_that_cannot_be_written_is_said_and_the_latch_held(
    tmp_path: Path, sockdir: Path, model_file: Path
) -> None:
    """The state file is written off the loop's thread; a write that fails is an event and a
    line on stderr, and the actuator stays latched (the loop holds it; a restart would not)."""
    sock = sockdir / "w.sock"
    cfg = _config(tmp_path, sock, model_file)
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        _wait(d, lambda a: a["command_a"] > 0.0)
        (tmp_path / "state" / "latches.json").mkdir()  # the rename over it fails
        (tmp_path / "ctl" / "stale").touch()
        _wait(d, lambda a: a["fault"] == "sensor_stale" and a["command_a"] == 0.0)
        (tmp_path / "ctl" / "stale").unlink()
        st = d.wait_until(d.status()["t"] + 0.3)
        assert st["actuators"]["wire1"]["latch"]["code"] == "sensor_stale"
        assert d.stop() == 0
    finally:
        d.kill()
    (log,) = (tmp_path / "logs").glob("*.mcap")
    failed = [e for e in read_log(log).topic("/events") if e["code"] == "latch_save_failed"]
    assert failed and failed[0]["level"] == "critical"
    assert "cannot save the latched faults" in failed[0]["message"]
    assert "latches.json" in failed[0]["message"]
    assert "error: cannot save the latched faults" in d.stderr
