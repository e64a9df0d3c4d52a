"""The `camera` backend (`smactl.daq.camera`): the simulated wire's strain measured by the
synthetic camera (the closed loop on camera strain through the real `ControlLoop`), a synthetic
camera with a latency (its frames' age logged as `latency_s`, compensated by the controller, the
log replayed bit for bit), a folder of frames captured on its thread around the real-time sim
(the frame's capture time as the reading's time: stale once the source ends), and the
refusals."""

from __future__ import annotations

import base64
import json
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from daemon_helpers import DaemonProc, make_config, sim_actuator
from daemon_logs import only_log, validate_all
from smactl import _core, experiments
from smactl.camera.calibration import Calibration
from smactl.camera.lens import THESIS_LENS
from smactl.camera.synthetic import SyntheticCamera
from smactl.daq.base import DaqError
from smactl.daq.camera import CameraBackend
from smactl.daq.plugins import create_backend, validate_options
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.mcaplog import (
    LogAttachment,
    McapLogger,
    encode_message,
    read_log,
    run_metadata,
    validate_log,
)
from smactl.replay import replay
from smactl.runlog import RunData
from smactl.runner import ActuatorSpec, ControlLoop
from smactl.runner.messages import camera_messages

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


def test_frames_and_markers_go_to_the_log_as_foxglove_images(tmp_path: Path) -> None:
    spec = {"source": "synthetic", "log_frames_every": 3}
    daq = CameraBackend(cameras={"w": spec})
    daq.open(["w"])
    path = tmp_path / "camera.mcap"
    logger = McapLogger(path, run=run_metadata("sim"))
    log = experiments.lossless(logger)
    for k in range(7):
        sample = daq.read()
        (frame,) = sample.cameras["w"]
        assert frame.ok and frame.index == k and (frame.image is not None) == (k % 3 == 0)
        for topic, msg in camera_messages("w", frame, k * TS, 0.0):
            log(topic, msg)
        daq.advance(TS)
    daq.close()
    logger.close()
    assert validate_log(path) == 7 + 3
    with open(path, "rb") as f:
        got = [(s.name, c.topic, json.loads(m.data)) for s, c, m in make_reader(f).iter_messages()]
    images = [m for name, topic, m in got if name == "foxglove.CompressedImage"]
    markers = [m for _, topic, m in got if topic == "/camera/w/markers"]
    assert [m["frame"] for m in markers] == list(range(7)) and len(images) == 3
    assert all(m["ok"] and len(m["dots_px"]) == 4 and "reason" not in m for m in markers)
    # The dots 1 mm apart at 150 px/mm, the tracked one still (the wire is cold).
    x0, y0, x1, y1 = markers[-1]["dots_px"]
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(150, rel=0.02)
    assert abs(markers[-1]["displacement_mm"]) < 1e-3
    first = images[0]
    assert first["format"] == "jpeg" and first["frame_id"] == "camera/w"
    assert first["timestamp"] == {"sec": 0, "nsec": 0}
    assert images[1]["timestamp"]["nsec"] == pytest.approx(3 * TS * 1e9, abs=1)
    pixels = cv2.imdecode(np.frombuffer(base64.b64decode(first["data"]), np.uint8), 0)
    assert pixels.shape == (250, 1032)
    # Off by default: no image, still the markers.
    daq = CameraBackend(cameras={"w": {"source": "synthetic"}})
    daq.open(["w"])
    (frame,) = daq.read().cameras["w"]
    daq.close()
    assert [t for t, _ in camera_messages("w", frame, 0.0, 0.0)] == ["/camera/w/markers"]


def test_the_daemon_logs_a_late_cameras_markers_frames_and_latency(
    tmp_path: Path, sockdir: Path, model_file: Path
) -> None:
    """`smactl run` (a subprocess) on the camera backend around the sim: a synthetic camera two
    periods late, every 10th frame logged; the log read back with the mcap library."""
    sock = sockdir / "s.sock"
    camera = {"source": "synthetic", "delay_s": 0.2, "log_frames_every": 5}
    cfg = make_config(
        tmp_path / "smactl.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        actuators=[sim_actuator(model_file)],
        backend="camera",
        options={"inner": "sim", "cameras": {"wire1": camera}},
        period_s=0.1,
    )
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        d.wait_until(2.0)
    finally:
        code = d.stop()
    assert code == 0, d.stderr
    log = read_log(only_log(tmp_path / "logs"))
    validate_all(log)
    states = log.topic("/sma/wire1/state")
    markers = log.topic("/camera/wire1/markers")
    images = log.topic("/camera/wire1/image")
    # (The first period may come late, the frame rendered before it judged stale by then.)
    assert len(states) >= 15 and all(s["valid"] for s in states if s["t"] >= 0.2), states
    # One marker per frame rendered, the first before the run's first period (its time < 0).
    frames = [m["frame"] for m in markers]
    assert frames == list(range(frames[0], frames[0] + len(frames))) and len(frames) >= 15
    assert all(m["ok"] for m in markers)
    # Each period's frame shows the wire 0.2 s before (once the run is that old), the state
    # says so in its latency, the markers in their capture time.
    late = [(s["t"], s["latency_s"]) for s in states if s["t"] >= 0.2]
    assert [lat for _, lat in late] == pytest.approx([0.2] * len(late), abs=1e-9)
    on_time = [m for m in markers if m["t"] >= 0.2]
    assert all(m["t"] - m["t_capture"] == pytest.approx(0.2, abs=1e-9) for m in on_time)
    # Every 5th frame's image, stamped with its capture time.
    stamps = [i["timestamp"]["sec"] + 1e-9 * i["timestamp"]["nsec"] for i in images]
    chosen = [max(m["t_capture"], 0.0) for m in markers if m["frame"] % 5 == 0]
    assert stamps == pytest.approx(chosen, abs=1e-9) and len(images) >= 3
    pixels = cv2.imdecode(np.frombuffer(base64.b64decode(images[-1]["data"]), np.uint8), 0)
    assert pixels.shape == (250, 1032)
    assert log.schemas["foxglove.CompressedImage"]["properties"]["data"]["contentEncoding"]
