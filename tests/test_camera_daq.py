"""The `camera` backend (`smactl.daq.camera`): the simulated wire's strain measured by the
synthetic camera (the closed loop on camera strain through the real `ControlLoop`), a folder
of frames captured on its thread around the real-time sim (the frame's capture time as the
reading's time: stale once the source ends), and the refusals."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from smactl.camera.calibration import Calibration
from smactl.camera.lens import THESIS_LENS
from smactl.camera.synthetic import SyntheticCamera
from smactl.daq.base import DaqError
from smactl.daq.camera import CameraBackend
from smactl.daq.plugins import create_backend, validate_options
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
