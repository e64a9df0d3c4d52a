"""The capture thread (`smactl.camera.capture`) on real sources: a video file written with
OpenCV (MJPG) and a folder of PNGs of the synthetic camera's frames, replayed in real time and
measured on the thread; dropped frames, the source's end, the clock mapping, bad sources. No
V4L2 device on the test machine: the device path is the same code after `VideoCapture.read`,
its clock mapping tested on stamps (`ClockMap`)."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from smactl.camera import CameraError
from smactl.camera.capture import CameraCapture, CaptureSettings, ClockMap
from smactl.camera.lens import THESIS_LENS, THESIS_ROI
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.synthetic import SyntheticCamera

POSITIONS = np.linspace(0.0, 1.5, 24)


def _tracker() -> MarkerTracker:
    return MarkerTracker(THESIS_LENS, MarkerSettings(THESIS_ROI))


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    camera = SyntheticCamera()
    return [camera.frame(float(x), seed=k) for k, x in enumerate(POSITIONS)]


def _run(source: Path, fps: float | None = None, **more) -> tuple[CameraCapture, list]:
    cap = CameraCapture(CaptureSettings(str(source), fps=fps, **more), _tracker())
    cap.start()
    deadline = time.monotonic() + 5.0
    while cap.fault is None and time.monotonic() < deadline:
        time.sleep(0.02)
    cap.stop()
    return cap, cap.drain()


def _video(frames: list[np.ndarray], path: Path) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 12.0, (1032, 250), False)
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def test_a_video_file_is_replayed_in_real_time_and_measured(frames, tmp_path: Path) -> None:
    path = _video(frames, tmp_path / "run.avi")
    t0 = time.monotonic()
    cap, samples = _run(path)
    assert cap.fault == f"camera source {path}: ended after 24 frames"
    assert [s.index for s in samples] == list(range(24)) and cap.dropped == 0
    # Captured at the file's own 12 fps (slow enough for a loaded CI machine to keep up) on
    # this process's monotonic clock.
    times = np.array([s.t_capture for s in samples])
    assert t0 <= times[0] and np.diff(times) == pytest.approx(np.full(23, 1 / 12), abs=1e-9)
    assert all(0.0 <= s.latency_s < 0.5 for s in samples)
    assert all(s.ok for s in samples)
    got = np.array([s.displacement_mm for s in samples])
    assert np.abs(got - POSITIONS).max() < 2e-3  # MJPG's artefacts included
    assert got / 100.0 == pytest.approx([s.strain for s in samples])


def test_the_device_loop_on_a_file_read_live(frames, tmp_path: Path) -> None:
    # The device's code path (`live`): frames as fast as they decode, the file's timestamps
    # as the driver's; the end of the file is a device gone silent for `timeout_s`.
    path = _video(frames, tmp_path / "live.avi")
    t0 = time.monotonic()
    cap, samples = _run(path, live=True, timeout_s=0.2)
    assert cap.fault == f"camera source {path}: disconnected"
    assert [s.index for s in samples] == list(range(24)) and cap.dropped == 0
    times = [s.t_capture for s in samples]
    assert t0 <= times[0] and times == sorted(times)
    assert all(s.t_capture <= s.t_ready for s in samples)
    got = np.array([s.displacement_mm for s in samples])
    assert np.abs(got - POSITIONS).max() < 2e-3


def test_a_folder_too_fast_to_keep_up_with_drops_frames(frames, tmp_path: Path) -> None:
    for k, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"f{k:03d}.png"), f)
    cap, samples = _run(tmp_path, fps=2000.0)  # 0.5 ms a frame: reading one takes longer
    assert cap.fault == f"camera source {tmp_path}: ended after 24 frames"
    assert cap.dropped > 0 and len(samples) + cap.dropped == 24
    idx = [s.index for s in samples]
    # Each sample's number: the samples before it and the frames dropped before it.
    assert idx == [i + s.dropped for i, s in enumerate(samples)]
    assert samples[-1].dropped <= cap.dropped
    for s in samples:
        if s.ok:  # the skipped frames' moves exceed the jump limit: those samples are bad
            assert s.displacement_mm == pytest.approx(POSITIONS[s.index], abs=2e-3)
        else:
            assert "jumped" in s.reason and np.isnan(s.strain)


def test_device_stamps_are_put_on_the_monotonic_clock() -> None:
    on_clock = ClockMap()
    assert on_clock.map(100.002, 100.010) == 100.002  # V4L2: CLOCK_MONOTONIC already
    other = ClockMap()  # a camera counting from its own power-up
    assert other.map(5.000, 1000.030) == pytest.approx(1000.030)
    assert other.map(5.040, 1000.060) == pytest.approx(1000.060)  # less delayed: new offset
    assert other.map(5.080, 1000.200) == pytest.approx(1000.100)  # late arrival, old capture
    assert ClockMap().map(0.0, 7.0) == 7.0


def test_bad_sources_are_named(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="no such file, folder or device"):
        CameraCapture(CaptureSettings(str(tmp_path / "none.avi")), _tracker()).start()
    with pytest.raises(CameraError, match=r"/dev/video97: cannot be opened as a device"):
        CameraCapture(CaptureSettings("/dev/video97"), _tracker()).start()
    with pytest.raises(CameraError, match="no images"):
        CameraCapture(CaptureSettings(str(tmp_path)), _tracker()).start()
    junk = tmp_path / "junk.avi"
    junk.write_text("not a video")
    with pytest.raises(CameraError, match="cannot be opened as a file"):
        CameraCapture(CaptureSettings(str(junk)), _tracker()).start()
