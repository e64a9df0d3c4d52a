"""The `camera` backend (`smactl.daq.camera`): the simulated wire's strain measured by the
synthetic camera (the closed loop on camera strain through the real `ControlLoop`), a synthetic
camera with a latency (its frames' age logged as `latency_s`, compensated by the controller, the
log replayed bit for bit), a folder of frames captured on its thread around the real-time sim
(the frame's capture time as the reading's time: stale once the source ends), and the
refusals."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from smactl import _core, experiments
from smactl.camera.calibration import Calibration
from smactl.camera.lens import THESIS_LENS
from smactl.camera.synthetic import SyntheticCamera
from smactl.daq.base import DaqError
from smactl.daq.camera import CameraBackend
from smactl.daq.plugins import create_backend, validate_options
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.mcaplog import LogAttachment, McapLogger, encode_message, run_metadata, validate_log
from smactl.replay import replay
from smactl.runlog import RunData
from smactl.runner import ActuatorSpec, ControlLoop

MODEL = Path(__file__).parent.parent / "python" / "smactl" / "data" / "default_model.json"
TS = 0.03


def test_the_loop_closes_on_the_synthetic_cameras_strain() -> None:
    daq = create_backend("camera", {"cameras": {"w": {"source": "synthetic"}}})
    assert isinstance(daq, CameraBackend) and not daq.hardware
    daq.open(["w"])
    loop = ControlLoop(daq, [ActuatorSpec("w", MODEL.read_text(), None, "default", "mpc", 0.1)], TS)
    loop.set_setpoint("w", 0.03)
    errors, strains = [], []
    for _ in range(60):
        out = loop.period()["w"]
        assert out["fault"] == "none" and out["valid"], out
        reading = daq.read().actuators["w"]
        errors.append(reading.strain - reading.strain_true)
        strains.append(reading.strain_true)
        loop.advance(TS)
    daq.close()
    # The camera reads the wire within 1e-5 strain (1 um on 100 mm) while the wire moves.
    assert np.ptp(strains) > 1e-4  # the wire heating towards the setpoint
    assert np.abs(errors).max() < 1e-5
    assert 0 < daq.latency_s["w"] < 0.5


def _late_camera_log(path: Path, delay_s: float, n: int = 150) -> Path:
    """A closed loop on a synthetic camera whose frames are `delay_s` old, logged as `smactl
    sim` logs (model and settings attached, so it replays)."""
    daq = CameraBackend(cameras={"w": {"source": "synthetic", "delay_s": delay_s}})
    model = MODEL.read_text()
    settings = _core.controller_settings()
    attachments = [
        LogAttachment("model.json", model.encode(), "application/json"),
        LogAttachment("controller.json", settings.encode(), "application/json"),
    ]
    logger = McapLogger(path, run=run_metadata("sim"), attachments=attachments)
    try:
        daq.open(["w"])
        loop = ControlLoop(daq, [ActuatorSpec("w", model)], TS, experiments.lossless(logger))
        for k in range(n):
            loop.set_setpoint("w", 0.03 if k < n // 2 else 0.02)
            loop.period()
            daq.advance(TS)
    finally:
        daq.close()
        logger.close()
    return path


def test_a_late_camera_is_judged_logged_and_replayed_by_its_frames_age(tmp_path: Path) -> None:
    daq = CameraBackend(cameras={"w": {"source": "synthetic", "delay_s": 2 * TS}})
    daq.open(["w"])
    seen = []
    for _ in range(100):
        r = daq.read().actuators["w"]
        seen.append((r.t, r.latency_s, r.strain, r.strain_true))
        daq.command({"w": 0.45})
        daq.advance(TS)
    daq.close()
    t, lat, strain, true = (np.array(c) for c in zip(*seen, strict=True))
    # Each reading is the frame of two periods ago (the first two: the first frame, as old as
    # the run so far): its time, its age and, on the heating wire, the strain then.
    assert lat == pytest.approx([0, TS] + [2 * TS] * 98)
    assert t == pytest.approx([0, 0] + [TS * k for k in range(98)])
    # (The wire expands 3-7e-6 a period before it transforms; the camera reads 1.5e-6.)
    assert np.abs(strain[2:] - true[:-2]).max() < 2e-6 < np.abs(strain[2:] - true[2:]).min()

    path = _late_camera_log(tmp_path / "late.mcap", 2 * TS)
    assert validate_log(path) == 300  # every message valid against its schema
    w = RunData.from_mcap(path).actuator("w")
    lat = w.state["latency_s"]
    assert np.all(lat[2:] == pytest.approx(2 * TS)) and np.all(w.state["valid"])
    res = replay(path)
    assert res.bit_exact, res.message()
    # The latency is part of what the controller was given: replayed without compensation
    # the decisions differ from the first period it was given a latency to advance over.
    off = replay(path, overrides={"latency_compensation": False}).actuators["w"]
    assert off.mismatch is not None and 1 <= off.mismatch.step < 5, off.mismatch


def test_no_camera_no_latency_in_the_log() -> None:
    # The sim alone: `latency_s` is not known, left out of every message as written.
    daq = SimBackend({"w": PlantConfig(seed=1)})
    daq.open(["w"])
    msgs: list[tuple[str, Mapping[str, Any]]] = []
    loop = ControlLoop(
        daq, [ActuatorSpec("w", MODEL.read_text())], TS, lambda t, m: msgs.append((t, m))
    )
    loop.set_setpoint("w", 0.03)
    for _ in range(5):
        loop.period()
        daq.advance(TS)
    daq.close()
    states = [json.loads(encode_message(m)) for t, m in msgs if t == "/sma/w/state"]
    assert len(states) == 5 and all("strain" in m and "latency_s" not in m for m in states)


def test_a_captured_folder_gives_the_frames_strain_and_age(tmp_path: Path) -> None:
    camera = SyntheticCamera()
    frames = tmp_path / "frames"
    frames.mkdir()
    for k, x in enumerate(np.linspace(0.0, 0.5, 10)):
        cv2.imwrite(str(frames / f"f{k:02d}.png"), camera.frame(float(x), seed=k))
    cal = tmp_path / "cal.json"
    Calibration(THESIS_LENS, 0.0, []).save(cal)
    spec = {"source": str(frames), "calibration": str(cal), "fps": 20.0, "length_mm": 50.0}
    daq = CameraBackend("sim", {"realtime": True}, {"w": spec})
    daq.open(["w"])
    try:
        time.sleep(0.2)
        r = daq.read().actuators["w"]
        # Frame k at k / 20 s: a fresh reading, strain = displacement / 50 mm.
        assert np.isfinite(r.strain) and 0 <= r.strain < 0.5 / 50 + 1e-4
        time.sleep(0.7)  # the folder ends at 0.5 s
        first = daq.read().actuators["w"]
        time.sleep(0.2)
        later = daq.read().actuators["w"]
        assert first.strain == pytest.approx(0.5 / 50, abs=4e-5)
        # Its time is the last frame's capture: it does not move, the loop sees it stale.
        assert later.t == pytest.approx(first.t, abs=0.02)
        assert daq._captures["w"].fault is not None
    finally:
        daq.close()


def test_refusals_name_the_camera(tmp_path: Path) -> None:
    daq = CameraBackend("sim", {}, {"w": {"source": str(tmp_path), "calibration": "x.json"}})
    with pytest.raises(DaqError, match=r"camera of w: .*x.json: cannot read"):
        daq.open(["w"])
    cal = tmp_path / "cal.json"
    Calibration(THESIS_LENS, 0.0, []).save(cal)
    daq = CameraBackend("sim", {}, {"w": {"source": str(tmp_path), "calibration": str(cal)}})
    with pytest.raises(DaqError, match="on simulated time"):
        daq.open(["w"])
    daq = CameraBackend(
        "sim",
        {"realtime": True},
        {"w": {"source": str(tmp_path / "no.avi"), "calibration": str(cal)}},
    )
    with pytest.raises(DaqError, match="no such file, folder or device"):
        daq.open(["w"])
    with pytest.raises(DaqError, match="cameras for actuators not configured: v"):
        CameraBackend("sim", {}, {"v": {"source": "synthetic"}}).open(["w"])
    problems = validate_options(CameraBackend, {"cameras": {"w": {"source": "x", "fps": -1}}})
    assert [str(p) for p in problems] and "fps" in str(problems[0])
