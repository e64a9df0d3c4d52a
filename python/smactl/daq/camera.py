"""`camera`: the strain of some actuators from a camera (`smactl.camera`, thesis section 2.6),
around any other backend, which still gives the input, current and voltage (and the strain of
the others).

```toml
[daq]
backend = "camera"
[daq.options]
inner = "can"                       # any backend name or module:Class
[daq.options.inner_options]         # the inner backend's own [daq.options]
[daq.options.cameras.wire1]
source = "/dev/video0"              # a V4L2 device (or its index), a video file, an image
                                    # folder, or "synthetic" (rendered at the wire's strain_true)
calibration = "cal.json"            # `smactl camera calibrate` (synthetic: its own lens)
roi = "0,263,1032,250"              # region of interest on the calibrated sensor
spacing_mm = 1.0                    # the dots' spacing
length_mm = 100.0                   # the wire's length
strain_at_reference = 0.0           # the wire's strain at the reference (first good) frame
fps = 60.0                          # device: requested; file/folder: replay rate
exposure = 100                      # device: CAP_PROP_EXPOSURE (the driver's unit)
delay_s = 0.0                       # synthetic: the frame shows the wire this long ago
log_frames_every = 0                # the daemon logs every Nth frame on /camera/ID/image (0: none)
log_frames_format = "jpeg"          # or "png"
```

A device, file or folder is read and measured on its own thread (`smactl.camera.capture`);
each read takes the newest frame's strain, its time the frame's capture time on the inner
backend's clock (the inner reading's time less the frame's age), so the loop's staleness check
judges the frame's age, not its arrival: dropped frames and a camera that stopped make the
reading stale like any sensor's. A bad frame (dots not found, blurred, jumped) is a NaN strain.
Each reading's `latency_s` is its frame's age at the read (capture time to the read: what
the loop logs and the controller compensates); the backend's `latency_s` holds each camera's
last ready-minus-capture time (the processing). Capture sources run on the wall clock: the
inner backend must be hardware (or the sim with `realtime = true`).

`synthetic` renders the marker (`smactl.camera.synthetic`: the thesis's sensor, region and lens)
at the inner wire's `strain_true` x length on every read and measures it, on the backend's own
time (for simulated wires: the whole closed loop on camera strain): the slide is at the wire's
length change (`strain_true` x length), dot 0 at the field's left at zero strain, so a 100 mm
wire's strains from 0 to 0.045 are in the field; the reference is the first read's
`strain_true`, and `strain_at_reference` is not used. `delay_s` makes it a camera with a
latency: each read renders the wire as it was `delay_s` earlier (interpolated between the reads
around then; the first read's until the reads reach back that far), and the reading's time and
latency say so.

Every frame measured since the last read is in the sample's `cameras` (`CameraFrame`: capture
time on the backend's clock, the dots, the displacement, good or bad and why), which the daemon
logs on `/camera/ID/markers`; every `log_frames_every`th frame also carries the frame
compressed, logged on `/camera/ID/image` as `foxglove.CompressedImage` (off by default: a
1032 x 250 JPEG is about 10-30 kB, so every frame at 33 Hz would be a few GB an hour).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from smactl.camera.calibration import load_calibration
from smactl.camera.capture import (
    CameraCapture,
    CameraSample,
    CaptureSettings,
    chosen,
    dots,
    encode_frame,
)
from smactl.camera.lens import THESIS_LENS, Lens, Roi
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.opencv import CameraError
from smactl.camera.synthetic import Marker, SyntheticCamera
from smactl.daq.base import CameraFrame, DaqBackend, DaqError, Sample
from smactl.daq.fault import InnerOptions
from smactl.daq.plugins import create_backend


class CameraSpec(BaseModel):
    """One actuator's camera (`[daq.options.cameras.ID]`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    source: str = Field(description="/dev/videoN, N, a video file, an image folder or synthetic")
    calibration: str | None = Field(None, description="calibration file (synthetic: optional)")
    roi: str = Field("0,263,1032,250", description="region of interest X,Y,W,H")
    spacing_mm: float = Field(1.0, gt=0, description="the dots' spacing (mm)")
    length_mm: float = Field(100.0, gt=0, description="the wire's length (mm)")
    track: int = Field(0, ge=0, le=1, description="the dot tracked")
    sign: int = Field(1, description="+1 or -1: the strain's direction along the dots")
    strain_at_reference: float = Field(0.0, description="the strain at the reference frame")
    fps: float | None = Field(None, gt=0, description="device: requested; file: replay rate")
    exposure: float | None = Field(None, description="device: CAP_PROP_EXPOSURE")
    max_jump_mm: float = Field(0.5, gt=0, description="a larger move between frames is bad")
    delay_s: float = Field(
        0.0, ge=0, le=10.0, description="synthetic: each frame shows the wire this long ago"
    )
    log_frames_every: int = Field(
        0, ge=0, description="log every Nth frame as foxglove.CompressedImage (0: none)"
    )
    log_frames_format: Literal["jpeg", "png"] = Field("jpeg", description="the logged frames'")


class CameraOptions(InnerOptions):
    """`[daq.options]` of the `camera` backend."""

    cameras: dict[str, CameraSpec] = Field(description="the cameras, by actuator")


class CameraBackend:
    """Strain from cameras around an inner backend (see the module's docstring)."""

    Options = CameraOptions

    def __init__(
        self,
        inner: str = "sim",
        inner_options: Mapping[str, Any] | None = None,
        cameras: Mapping[str, Mapping[str, Any]] | None = None,
        *,
        backend: DaqBackend | None = None,
    ) -> None:
        """`backend`: an inner backend already built (from code; `inner` and `inner_options`
        are then not used)."""
        opts = CameraOptions.model_validate(
            {"inner": inner, "inner_options": dict(inner_options or {}), "cameras": cameras or {}}
        )
        self.inner: DaqBackend = backend or create_backend(opts.inner, opts.inner_options)
        self.hardware: bool = self.inner.hardware
        self.specs = opts.cameras
        self._captures: dict[str, CameraCapture] = {}
        self._synthetic: dict[str, tuple[SyntheticCamera, MarkerTracker, float]] = {}
        #: Per synthetic camera, the wire's (time, strain_true) not older than its delay.
        self._seen: dict[str, deque[tuple[float, float]]] = {}
        self._trackers: dict[str, MarkerTracker] = {}
        self._frames = 0
        #: Each camera's last ready-minus-capture time (s).
        self.latency_s: dict[str, float] = {}

    def _tracker(self, name: str, spec: CameraSpec) -> MarkerTracker:
        try:
            lens: Lens = (
                load_calibration(Path(spec.calibration)).lens if spec.calibration else THESIS_LENS
            )
            if spec.calibration is None and spec.source != "synthetic":
                raise CameraError("a calibration file is needed (calibration = ...)")
            settings = MarkerSettings(
                Roi.parse(spec.roi),
                spacing_mm=spec.spacing_mm,
                wire_length_mm=spec.length_mm,
                track=spec.track,
                sign=float(spec.sign),
                max_jump_mm=spec.max_jump_mm,
            )
            return MarkerTracker(lens, settings)
        except CameraError as e:
            raise DaqError(f"camera of {name}: {e}") from None

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Opens the inner backend, then each camera (a `DaqError` naming the one that fails)."""
        unknown = sorted(set(self.specs) - set(actuators))
        if unknown:
            raise DaqError(f"cameras for actuators not configured: {', '.join(unknown)}")
        self.inner.open(actuators, sensors)
        for name, spec in self.specs.items():
            tracker = self._tracker(name, spec)
            if spec.source == "synthetic":
                roi = tracker.settings.roi
                camera = SyntheticCamera(Marker(spacing_mm=spec.spacing_mm), roi=roi)
                self._synthetic[name] = (camera, tracker, math.nan)
                continue
            if not self.hardware:
                raise DaqError(
                    f"camera of {name}: source {spec.source} runs on the wall clock, the inner "
                    f"backend {type(self.inner).__name__} on simulated time (use a hardware "
                    "backend, the sim with realtime = true, or source = synthetic)"
                )
            settings = CaptureSettings(
                spec.source,
                fps=spec.fps,
                exposure=spec.exposure,
                image_every=spec.log_frames_every,
                image_format=spec.log_frames_format,
            )
            capture = CameraCapture(settings, tracker)
            try:
                capture.start()
            except CameraError as e:
                self.close()
                raise DaqError(f"camera of {name}: {e}") from None
            self._captures[name] = capture

    def read(self) -> Sample:
        """The inner sample with the cameras' strains (and their frames' times)."""
        sample = self.inner.read()
        actuators = dict(sample.actuators)
        frames: dict[str, list[CameraFrame]] = {}
        now = time.monotonic()
        for name, capture in self._captures.items():
            reading = actuators.get(name)
            # Every frame since the last read, its capture time on the backend's clock.
            shift = (reading.t if reading is not None else sample.t) - now
            frames[name] = [
                _frame(s, s.t_capture + shift, self.specs[name]) for s in capture.drain()
            ]
            if reading is None:
                continue
            frame = capture.latest()
            spec = self.specs[name]
            if frame is None:
                actuators[name] = replace(reading, strain=math.nan, t=-math.inf)
                continue
            self.latency_s[name] = frame.latency_s
            strain = frame.strain + spec.strain_at_reference
            age = now - frame.t_capture
            actuators[name] = replace(reading, strain=strain, t=reading.t - age, latency_s=age)
        for name, (camera, tracker, first) in self._synthetic.items():
            reading = actuators.get(name)
            if reading is None or not math.isfinite(reading.strain_true):
                continue
            spec = self.specs[name]
            if math.isnan(first):
                first = reading.strain_true
                self._synthetic[name] = (camera, tracker, first)
            t_seen, strain_seen = self._delayed(name, reading.t, reading.strain_true, spec)
            t0 = time.perf_counter()
            self._frames += 1
            # The slide at the wire's length change: dot 0 at its place in the field at zero
            # strain, so the 100 mm wire's 0 to 0.045 stays in the 6.9 mm field.
            position = strain_seen * spec.length_mm
            image = camera.frame(position, seed=self._frames)
            m = tracker.measure(image)
            self.latency_s[name] = time.perf_counter() - t0
            actuators[name] = replace(
                reading, strain=m.strain + first, t=t_seen, latency_s=reading.t - t_seen
            )
            index = self._frames - 1
            keep = chosen(index, spec.log_frames_every)
            frames[name] = [
                CameraFrame(
                    t_seen,
                    index,
                    m.ok,
                    m.reason,
                    m.displacement_mm,
                    m.strain + first,
                    dots(m.dots_px),
                    processing_s=self.latency_s[name],
                    image=encode_frame(image, spec.log_frames_format) if keep else None,
                    image_format=spec.log_frames_format if keep else "",
                )
            ]
        return replace(sample, actuators=actuators, cameras={**sample.cameras, **frames})

    def _delayed(
        self, name: str, t: float, strain_true: float, spec: CameraSpec
    ) -> tuple[float, float]:
        """The (time, strain_true) a synthetic camera with `delay_s` shows at `t`: the wire at
        `t - delay_s`, interpolated between the reads around it (a camera captures whether or
        not the loop reads: a late period does not make the frame older); the first read's
        while the reads do not reach back that far."""
        seen = self._seen.setdefault(name, deque())
        seen.append((t, strain_true))
        # A period's rounding must not put a whole-period delay between the wrong two reads.
        due = t - spec.delay_s
        while len(seen) > 2 and seen[1][0] <= due + 1e-9:
            seen.popleft()
        (t0, y0), (t1, y1) = seen[0], seen[min(1, len(seen) - 1)]
        if t0 > due + 1e-9 or t1 <= t0:
            return t0, y0
        w = min(max((due - t0) / (t1 - t0), 0.0), 1.0)
        return due, y0 + w * (y1 - y0)

    def command(self, currents: Mapping[str, float]) -> None:
        """To the inner backend."""
        self.inner.command(currents)

    def advance(self, dt: float) -> None:
        """To the inner backend."""
        self.inner.advance(dt)

    def close(self) -> None:
        """Stops the cameras and closes the inner backend; safe to call twice."""
        for capture in self._captures.values():
            capture.stop()
        self._captures.clear()
        self.inner.close()


def _frame(s: CameraSample, t_capture: float, spec: CameraSpec) -> CameraFrame:
    """A captured frame's sample as the backend reports it (`t_capture` on its clock)."""
    return CameraFrame(
        t_capture,
        s.index,
        s.ok,
        s.reason,
        s.displacement_mm,
        s.strain + spec.strain_at_reference,
        s.dots_px,
        s.dropped,
        s.latency_s,
        s.image,
        spec.log_frames_format if s.image is not None else "",
    )
