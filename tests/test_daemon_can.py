"""The daemon on the `can` backend against the device emulator on a python-can `virtual` bus.

The virtual bus lives inside one process, so the daemon subprocess runs a small launcher that
starts the emulator on a thread and then `smactl run` (the real CLI entry point) on its main
thread. The test drives the emulator through files: `silent` (the device stops sending while the
file exists) and `garbage` (a burst of garbled and foreign frames, once)."""

from __future__ import annotations

import json
import math
import signal
import textwrap
import time
from pathlib import Path

import pytest

from daemon_helpers import PYTHON, DaemonProc, make_config
from daemon_logs import events, only_log, validate_all
from smactl.mcaplog import read_log

LAUNCHER = textwrap.dedent(
    """
    import json, os, random, sys, threading, time
    import can
    from smactl.daq.emulator import DeviceEmulator
    from smactl.daq.can import Codec, MEASUREMENT

    ctl, config, channel = sys.argv[1], sys.argv[2], sys.argv[3]
    emu = DeviceEmulator("virtual", channel, channels=1, sensors=1, period_s=0.01).start()

    def drive():
        rng = random.Random(7)
        injector = can.Bus(interface="virtual", channel=channel)
        ours = [m.frame_id for m in Codec().db.messages]
        done_garbage = False
        while True:
            emu.silent = os.path.exists(os.path.join(ctl, "silent"))
            if not done_garbage and os.path.exists(os.path.join(ctl, "garbage")):
                done_garbage = True
                emu.corrupt(3)  # 30 ms of garbled measurements: below the stale limit
                for _ in range(300):
                    fid = rng.choice([*ours, rng.randrange(0x800)])
                    data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
                    injector.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            time.sleep(0.005)

    threading.Thread(target=drive, daemon=True).start()
    from smactl.cli import main
    code = main(["run", "--config", config])
    time.sleep(0.1)
    last = list(emu.commands)[-1] if emu.commands else None
    json.dump({"code": code, "commands": len(emu.commands), "last": last,
               "outputs_on": emu.outputs_on(), "error": repr(emu.error)},
              open(os.path.join(ctl, "emulator.json"), "w"))
    emu.stop()
    sys.exit(code)
    """
)


def test_can_backend_with_emulator_silence_and_garbage(tmp_path: Path, sockdir, model_file):
    sock, logs, ctl = sockdir / "s.sock", tmp_path / "logs", tmp_path / "ctl"
    ctl.mkdir()
    launcher = tmp_path / "launch.py"
    launcher.write_text(LAUNCHER)
    period = 0.03
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=logs,
        backend="can",
        options={"interface": "virtual", "channel": f"smactl-{tmp_path.name}", "timeout_s": 0.1},
        period_s=period,
        actuators=[{"name": "wire1", "model": model_file, "mode": "open-loop"}],
        sensors=[{"name": "shaft"}],
    )
    d = DaemonProc(
        cfg, sock, argv=[PYTHON, str(launcher), str(ctl), str(cfg), f"smactl-{tmp_path.name}"]
    )
    try:
        d.wait_ready()
        st = d.wait_until(0.5)
        assert st["hardware"] is True
        assert st["actuators"]["wire1"]["idle"]  # open loop without a current: zero
        r = d.cli("set", "--current", "0.3")
        assert r.returncode == 0, r.stderr
        t_on = d.status()["t"]
        st = d.wait_until(t_on + 1.0)
        a = st["actuators"]["wire1"]
        assert a["fault"] == "none" and a["command_a"] == pytest.approx(0.3)
        assert a["current_a"] == pytest.approx(0.3, abs=2e-3)  # the device's measurement
        assert math.isfinite(a["strain"])

        (ctl / "silent").touch()  # the device goes quiet
        end = time.monotonic() + 10
        while d.status()["actuators"]["wire1"]["fault"] != "sensor_stale":
            assert time.monotonic() < end, d.status()
            time.sleep(0.02)
        t_silent = d.status()["t"]
        assert d.status()["actuators"]["wire1"]["command_a"] == 0.0  # open loop, yet zero
        d.wait_until(t_silent + 0.5)
        (ctl / "silent").unlink()
        # The device is back, the fault stays latched (a hardware backend) until cleared.
        st = d.wait_until(d.status()["t"] + 0.5)
        a = st["actuators"]["wire1"]
        assert a["fault"] == "sensor_stale" and a["command_a"] == 0.0 and a["latch"]
        r = d.cli("clear", "wire1", "--reason", "device back")
        assert r.returncode == 0, r.stderr
        assert d.status()["actuators"]["wire1"]["idle"]  # restarted idle: told a current again
        assert d.cli("set", "--current", "0.3").returncode == 0
        t_back = d.status()["t"]
        # After a clear the current ramps up from 0 over clear_ramp_s (1 s) from the first
        # driven period: the set current once the ramp is over.
        d.wait_until(t_back + 1.0 + 0.3)
        assert d.status()["actuators"]["wire1"]["command_a"] == pytest.approx(0.3)

        (ctl / "garbage").touch()  # garbled and foreign frames: counted, never readings
        d.wait_until(d.status()["t"] + 0.8)
        st = d.status()
        diag = st["daq"]["diagnostics"]
        assert diag["garbled"] >= 20 and diag["foreign"] > 0, diag
        assert st["actuators"]["wire1"]["fault"] == "none" and st["healthy"]
        assert d.stop(signal.SIGTERM) == 0
    finally:
        d.kill()

    emu = json.loads((ctl / "emulator.json").read_text())
    assert emu["code"] == 0 and emu["error"] == "None"
    assert emu["commands"] > 50
    assert emu["last"]["Enable"] == 0 and emu["last"]["Current"] == 0.0  # left at zero
    assert emu["outputs_on"] is False  # the host said it was stopping

    log = read_log(only_log(logs))
    assert log.complete
    validate_all(log)
    assert log.metadata["run"]["backend"] == "can"
    codes = [e["code"] for e in events(log, actuator="wire1")]
    assert "sensor_stale" in codes
    i = codes.index("sensor_stale")
    assert codes[i + 1 : i + 3] == ["fault_latch_cleared", "fault_cleared"]
    assert codes.count("sensor_stale") == 1  # the garbage caused no fault
    state = log.topic("/sma/wire1/state")
    control = log.topic("/sma/wire1/control")
    stale = [
        c["command_a"] for s, c in zip(state, control, strict=True) if s["fault"] == "sensor_stale"
    ]
    assert stale and set(stale) == {0.0}
    on = [s for s in state if s["t"] > t_on + 0.5 and s["fault"] == "none" and s["t"] < t_silent]
    assert on and all(abs(s["current_a"] - 0.3) < 5e-3 for s in on)
    # the sensor channel's bridge voltages are logged (no calibration: forces null)
    force = log.topic("/sensor/shaft/force")
    assert len(force) > 100
    assert force[-1]["volts"][0] == pytest.approx(0.5, abs=0.0125)
    assert force[-1]["fx_n"] is None
