"""Frames captured on their own thread and measured there: a V4L2 device (`/dev/video0`, or
its index), a video file or a folder of images, read with `cv2.VideoCapture` (a folder: its
images in name order), each frame measured by a
`MarkerTracker` as it arrives; the consumer takes the latest sample (`latest`) or all since it
last asked (`drain`).

Clocks: each frame's capture time is put on the consumer's monotonic clock (`time.monotonic`
by default). A device's frames carry the driver's buffer time (`CAP_PROP_POS_MSEC`); V4L2 stamps
buffers on CLOCK_MONOTONIC, which is `time.monotonic`'s clock on Linux, so a stamp within
`MONOTONIC_SLACK_S` of the arrival is taken as it is; any other stamp is mapped by the smallest
arrival-minus-stamp seen (the least-delayed frame fixes the offset). A file or folder is replayed
in real time at its frame rate: frame k is captured at start + k / fps. A sample's age is judged
from its capture time (a frame that arrives on time but was taken two periods ago is old), and
its `latency_s` is ready minus capture.

Faults: frames missed (a device's stamps further apart than 1.5 frame periods, or a replay that
fell behind and skipped frames) are counted in `dropped`; a source that stops (the end of a
file, a device that no longer delivers) sets `fault` with the reason. The daemon's strain source
on top of this is the `camera` backend (`smactl.daq.camera`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smactl.camera.marker import MarkerTracker
from smactl.camera.opencv import CameraError, cv2

#: A device stamp this close to the arrival time is already on the monotonic clock.
MONOTONIC_SLACK_S = 1.0
#: The images a folder source reads.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm")


@dataclass(frozen=True)
class CaptureSettings:
    """The source and how it is read.

    `source`: `/dev/videoN` or N (a V4L2 device), a video file or a folder of images; `fps`: a
    device's requested frame rate, a file's or folder's replay rate (default: the file's own,
    a folder's 30); `exposure`: a device's exposure (`CAP_PROP_EXPOSURE`, the driver's unit;
    None: left as it is); `timeout_s`: a device that delivers nothing this long has stopped;
    `keep`: the samples kept for `drain`; `live`: read a file as a device is read (as fast as it
    delivers, its own timestamps taken as the driver's stamps: the device's code on a file)."""

    source: str
    fps: float | None = None
    exposure: float | None = None
    timeout_s: float = 1.0
    keep: int = 1024
    live: bool = False
    #: Every this many frames (from the first) the sample carries the frame compressed (0:
    #: never), in `image_format` (`jpeg` or `png`).
    image_every: int = 0
    image_format: str = "jpeg"

    def kind(self) -> str:
        """`device`, `folder` or `file`."""
        if self.source.isdigit() or self.source.startswith("/dev/video"):
            return "device"
        return "folder" if Path(self.source).is_dir() else "file"


@dataclass(frozen=True)
class CameraSample:
    """One frame measured: its number, its capture time and when the measurement was ready
    (both on the consumer's clock), the strain and displacement (NaN for a bad sample, with the
    reason) and the frames dropped before it (from the start)."""

    index: int
    t_capture: float
    t_ready: float
    strain: float
    displacement_mm: float
    ok: bool
    reason: str
    dropped: int
    #: The dots' undistorted centroids in the region's pixels (x0, y0, x1, y1), NaN if not found.
    dots_px: tuple[float, float, float, float] = (math.nan,) * 4
    #: The frame compressed (`CaptureSettings.image_every`), else None.
    image: bytes | None = None

    @property
    def latency_s(self) -> float:
        """Ready minus captured."""
        return self.t_ready - self.t_capture


def chosen(index: int, every: int) -> bool:
    """True if frame `index` is one of every `every`th (from frame 0) kept as an image (0:
    none)."""
    return every > 0 and index % every == 0


def encode_frame(frame: NDArray[np.uint8], fmt: str) -> bytes:
    """A frame compressed as `jpeg` (quality 90) or `png` (CameraError for another format)."""
    cv = cv2()
    if fmt == "jpeg":
        ok, buf = cv.imencode(".jpg", frame, [cv.IMWRITE_JPEG_QUALITY, 90])
    elif fmt == "png":
        ok, buf = cv.imencode(".png", frame, [cv.IMWRITE_PNG_COMPRESSION, 3])
    else:
        raise CameraError(f"image format {fmt!r}: jpeg or png expected")
    if not ok:
        raise CameraError(f"the frame could not be compressed as {fmt}")
    return bytes(buf.tobytes())


def dots(points: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The two dots' (x, y) rows as (x0, y0, x1, y1)."""
    p = np.asarray(points, dtype=float).reshape(-1)
    return (float(p[0]), float(p[1]), float(p[2]), float(p[3]))


class ClockMap:
    """A device's frame stamps put on the consumer's monotonic clock: a stamp within
    `MONOTONIC_SLACK_S` of its arrival is on that clock already (V4L2's CLOCK_MONOTONIC); any
    other is shifted by the smallest arrival-minus-stamp seen (the least-delayed frame's), a
    stamp of 0 or none by nothing (its arrival is its time)."""

    def __init__(self) -> None:
        self.offset: float | None = None

    def map(self, stamp: float, arrival: float) -> float:
        """The capture time of a frame stamped `stamp` that arrived at `arrival`."""
        if not (math.isfinite(stamp) and stamp > 0):
            return arrival
        if abs(arrival - stamp) < MONOTONIC_SLACK_S:
            return stamp
        delay = arrival - stamp
        self.offset = delay if self.offset is None else min(self.offset, delay)
        return stamp + self.offset


class _Folder:
    """A folder of images read like a `cv2.VideoCapture` (name order)."""

    def __init__(self, path: Path) -> None:
        self.files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"{path}: no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
        self.next = 0

    def grab_at(self, k: int) -> tuple[bool, Any]:
        if k >= len(self.files):
            return False, None
        img = cv2().imread(str(self.files[k]), cv2().IMREAD_GRAYSCALE)
        return img is not None, img


class CameraCapture:
    """The capture thread: `start`, then `latest`/`drain`, `fault`, `stop`."""

    def __init__(
        self,
        settings: CaptureSettings,
        tracker: MarkerTracker,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.settings = settings
        self.tracker = tracker
        self.clock = clock
        self._lock = threading.Lock()
        self._samples: deque[CameraSample] = deque(maxlen=settings.keep)
        self._latest: CameraSample | None = None
        self._fault: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock_map = ClockMap()
        self.dropped = 0
        self.frames = 0

    # -- the consumer's side --------------------------------------------------------------

    def start(self) -> None:
        """Opens the source (a `CameraError` naming it when it cannot be) and starts the thread."""
        source = self._open()
        self._thread = threading.Thread(
            target=self._run, args=(source,), name="camera-capture", daemon=True
        )
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stops the thread and releases the source."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def latest(self) -> CameraSample | None:
        """The newest sample (good or bad), None before the first frame."""
        with self._lock:
            return self._latest

    def drain(self) -> list[CameraSample]:
        """The samples since the last call (at most `keep`), oldest first."""
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        return out

    @property
    def fault(self) -> str | None:
        """Why the source stopped delivering (None while it delivers)."""
        with self._lock:
            return self._fault

    # -- the thread's side ----------------------------------------------------------------

    def _open(self) -> Any:
        s = self.settings
        cv = cv2()
        kind = s.kind()
        if kind == "folder":
            return _Folder(Path(s.source))
        if kind == "file" and not Path(s.source).is_file():
            raise CameraError(f"camera source {s.source}: no such file, folder or device")
        index: int | str = int(s.source) if s.source.isdigit() else s.source
        cap = cv.VideoCapture(index, cv.CAP_V4L2) if kind == "device" else cv.VideoCapture(index)
        if not cap.isOpened():
            raise CameraError(f"camera source {s.source}: cannot be opened as a {kind}")
        if kind == "device":
            if s.fps is not None:
                cap.set(cv.CAP_PROP_FPS, s.fps)
            if s.exposure is not None:
                cap.set(cv.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: manual
                cap.set(cv.CAP_PROP_EXPOSURE, s.exposure)
        return cap

    def _publish(self, sample: CameraSample) -> None:
        with self._lock:
            self._latest = sample
            self._samples.append(sample)

    def _set_fault(self, reason: str) -> None:
        with self._lock:
            self._fault = reason

    def _measure(self, frame: NDArray[np.uint8], index: int, t_capture: float) -> None:
        m = self.tracker.measure(frame)
        ready = self.clock()
        self.frames += 1
        every = self.settings.image_every
        image = encode_frame(frame, self.settings.image_format) if chosen(index, every) else None
        self._publish(
            CameraSample(
                index,
                t_capture,
                ready,
                m.strain,
                m.displacement_mm,
                m.ok,
                m.reason,
                self.dropped,
                dots(m.dots_px),
                image,
            )
        )

    def _run(self, source: Any) -> None:
        try:
            replay = isinstance(source, _Folder) or self.settings.kind() == "file"
            if replay and not (self.settings.live and not isinstance(source, _Folder)):
                self._replay(source)
            else:
                self._device(source)
        except Exception as e:  # the thread's end is a fault, never a silent death
            self._set_fault(f"camera source {self.settings.source}: {type(e).__name__}: {e}")
        finally:
            if not isinstance(source, _Folder):
                source.release()

    def _replay(self, source: Any) -> None:
        """A file or folder in real time: frame k captured at start + k / fps; a frame whose
        time has passed by a period when the previous one is done is skipped (dropped)."""
        cv = cv2()
        fps = self.settings.fps
        if fps is None:
            own = 0.0 if isinstance(source, _Folder) else float(source.get(cv.CAP_PROP_FPS))
            fps = own if own > 0 else 30.0
        period = 1.0 / fps
        start = self.clock()
        k = 0
        while not self._stop.is_set():
            due = start + k * period
            wait = due - self.clock()
            if wait > 0:
                self._stop.wait(wait)
            behind = int((self.clock() - due) / period)
            if isinstance(source, _Folder):
                behind = min(behind, len(source.files) - k)
                if behind > 0:
                    self.dropped += behind
                    k += behind
                    due = start + k * period
                ok, frame = source.grab_at(k)
            else:
                for _ in range(max(behind, 0)):
                    if not source.grab():
                        break
                    self.dropped += 1
                    k += 1
                due = start + k * period
                ok, frame = source.read()
            if not ok:
                self._set_fault(f"camera source {self.settings.source}: ended after {k} frames")
                return
            self._measure(frame, k, due)
            k += 1

    def _device(self, cap: Any) -> None:
        """A live device: each frame stamped by the driver and put on the consumer's clock."""
        cv = cv2()
        last_stamp: float | None = None
        fps = self.settings.fps or float(cap.get(cv.CAP_PROP_FPS)) or 30.0
        k = 0
        last_good = self.clock()
        while not self._stop.is_set():
            ok, frame = cap.read()
            arrival = self.clock()
            if not ok:
                # No frame: a device that stays silent `timeout_s` (or closed) has stopped.
                if arrival - last_good >= self.settings.timeout_s or not cap.isOpened():
                    self._set_fault(f"camera source {self.settings.source}: disconnected")
                    return
                self._stop.wait(0.001)
                continue
            last_good = arrival
            stamp = float(cap.get(cv.CAP_PROP_POS_MSEC)) / 1000.0
            t_capture = self._clock_map.map(stamp, arrival)
            if last_stamp is not None and math.isfinite(stamp):
                gap = stamp - last_stamp
                if gap > 1.5 / fps:
                    self.dropped += round(gap * fps) - 1
            last_stamp = stamp
            self._measure(frame, k, t_capture)
            k += 1
