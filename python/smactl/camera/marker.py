"""The marker measurement (thesis section 2.6): in a region of interest, the two dots found
(Otsu threshold, connected components), their sub-pixel centroids (darkness-weighted), the
points undistorted with the calibration shifted to the region's origin, the scale from their
known spacing, the chosen dot tracked along the dots' axis; strain = displacement / wire length,
zeroed at the reference frame (where the scale is taken too).

A frame whose dots are not found, are blurred, whose spacing changed or whose dot jumped
implausibly far since the last good frame is a bad sample: NaN with the reason, never a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smactl.camera.lens import Lens, Roi
from smactl.camera.opencv import CameraError, cv2

NAN = float("nan")
#: The blobs are searched for on a copy binned by this factor.
BIN = 4


@dataclass(frozen=True)
class MarkerSettings:
    """The marker and the limits of a good sample.

    `roi`: the region of interest on the sensor (frames are either that size, or the
    calibration's full size and cropped to it); `spacing_mm`: the dots' nominal spacing;
    `wire_length_mm`: the wire's length (strain = displacement / length); `track`: the dot
    tracked (0: the left or upper one, 1: the other); `sign`: +1 when the strain grows with the
    tracked dot moving from dot 0 towards dot 1, -1 otherwise; `min_area_px`: a dot's smallest
    area; `max_edge_px`: the widest edge (20-80 % of the contrast) of a sharp dot; `max_jump_mm`:
    the largest move between good frames; `max_spacing_change`: the largest relative change of
    the dots' spacing from the reference frame."""

    roi: Roi
    spacing_mm: float = 1.0
    wire_length_mm: float = 100.0
    track: int = 0
    sign: float = 1.0
    min_area_px: int = 30
    max_edge_px: float = 3.0
    max_jump_mm: float = 0.5
    max_spacing_change: float = 0.05

    def __post_init__(self) -> None:
        for name in ("spacing_mm", "wire_length_mm", "max_edge_px", "max_jump_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise CameraError(f"marker {name} = {value}: a positive number expected")
        if self.track not in (0, 1):
            raise CameraError(f"marker track = {self.track}: dot 0 or 1 expected")
        if self.sign not in (1.0, -1.0):
            raise CameraError(f"marker sign = {self.sign}: +1 or -1 expected")


@dataclass
class Sample:
    """One frame's measurement; `ok` False with `reason` for a bad sample (then the numbers
    that could not be had are NaN). Points are in the region's pixels: `raw_px` as seen,
    `dots_px` undistorted."""

    ok: bool
    reason: str = ""
    displacement_mm: float = NAN
    strain: float = NAN
    raw_px: NDArray[np.float64] = field(default_factory=lambda: np.full((2, 2), NAN))
    dots_px: NDArray[np.float64] = field(default_factory=lambda: np.full((2, 2), NAN))
    spacing_px: float = NAN
    edge_px: float = NAN
    mm_per_px: float = NAN


def _centroid(
    gray: NDArray[np.uint8], box: tuple[int, int, int, int], threshold: float
) -> tuple[float, float, float]:
    """The darkness-weighted centroid of the dot in `box` (x, y, w, h, padded) and its edge
    width: the pixels between 20 % and 80 % of the contrast per pixel of perimeter. The paper's
    level is the median of the window's rim, the ink's the window's 2nd percentile."""
    x, y, w, h = box
    win = gray[y : y + h, x : x + w].astype(np.float32)
    rim = np.concatenate([win[0], win[-1], win[1:-1, 0], win[1:-1, -1]])
    white = float(np.median(rim))
    dark = float(np.partition(win.ravel(), win.size // 50)[win.size // 50])
    if white - dark < 0.25 * max(white - threshold, 1.0):
        return NAN, NAN, NAN
    level = (white - win) / max(white - dark, 1.0)
    weight = np.clip((level - 0.1) / 0.9, 0.0, 1.0)
    total = float(weight.sum())
    if total <= 0:
        return NAN, NAN, NAN
    cx = float((weight.sum(axis=0) * np.arange(w)).sum()) / total + x
    cy = float((weight.sum(axis=1) * np.arange(h)).sum()) / total + y
    band = float(np.count_nonzero((level > 0.2) & (level < 0.8)))
    perimeter = 2.0 * math.sqrt(math.pi * total)
    return cx, cy, band / perimeter


class MarkerTracker:
    """Measures frames one after the other against the reference (the first good frame after
    construction or `reset`)."""

    def __init__(self, lens: Lens, settings: MarkerSettings) -> None:
        """`lens`: the calibration, made on full frames (shifted here to the region)."""
        settings.roi.check_inside(lens.width, lens.height, "the calibration's image")
        self.settings = settings
        self.full_size = (lens.height, lens.width)
        self.lens = lens.shifted(settings.roi)
        self._k = self.lens.matrix()
        self._d = self.lens.distortion()
        self.reset()

    def reset(self) -> None:
        """The next good frame becomes the reference (zero displacement, the scale)."""
        self._ref: tuple[NDArray[np.float64], NDArray[np.float64], float] | None = None
        self._last: float | None = None

    def crop(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8] | None:
        """The region of a frame (grayscale), or None when the frame is neither the region's
        nor the calibration's size."""
        r = self.settings.roi
        if frame.ndim == 3:
            frame = cv2().cvtColor(frame, cv2().COLOR_BGR2GRAY)
        if frame.shape == (r.height, r.width):
            return frame
        if frame.shape == self.full_size:
            return frame[r.y : r.y + r.height, r.x : r.x + r.width]
        return None

    def find(self, frame: NDArray[np.uint8]) -> Sample:
        """The dots in one frame (no reference, no limits but finding them and sharpness)."""
        cv = cv2()
        s = self.settings
        gray = self.crop(frame)
        if gray is None:
            h, w = frame.shape[:2]
            r = s.roi
            return Sample(
                False,
                f"frame {w} x {h} is neither the region ({r.width} x {r.height}) nor the "
                f"calibration's image ({self.full_size[1]} x {self.full_size[0]})",
            )
        # The blobs are found on a 4x smaller copy (a 16th of the pixels), then measured on
        # the full-resolution frame.
        hh, ww = gray.shape
        small = cv.resize(gray, (ww // BIN, hh // BIN), interpolation=cv.INTER_AREA)
        threshold, binary = cv.threshold(small, 0, 255, cv.THRESH_BINARY_INV | cv.THRESH_OTSU)
        n, _, stats, _ = cv.connectedComponentsWithStats(binary, connectivity=8)
        sh, sw = binary.shape
        min_area = s.min_area_px / BIN**2
        blobs = [
            stats[k]
            for k in range(1, n)
            if stats[k, cv.CC_STAT_AREA] >= min_area
            and stats[k, 0] > 0
            and stats[k, 1] > 0
            and stats[k, 0] + stats[k, 2] < sw
            and stats[k, 1] + stats[k, 3] < sh
        ]
        blobs.sort(key=lambda b: -int(b[cv.CC_STAT_AREA]))
        if len(blobs) < 2:
            return Sample(False, f"dots not found ({len(blobs)} dark blob(s) in the region)")
        big = blobs[:2]
        areas = sorted(int(b[cv.CC_STAT_AREA]) for b in big)
        if areas[0] < 0.5 * areas[1] or (len(blobs) > 2 and blobs[2][4] > 0.5 * areas[0]):
            return Sample(False, f"dots not found ({len(blobs)} dark blobs, no two alike)")
        pts = []
        edges = []
        for b in big:
            pad = 2 * BIN
            x0, y0 = max(int(b[0]) * BIN - pad, 0), max(int(b[1]) * BIN - pad, 0)
            x1 = min(int(b[0] + b[2]) * BIN + pad, ww)
            y1 = min(int(b[1] + b[3]) * BIN + pad, hh)
            cx, cy, edge = _centroid(gray, (x0, y0, x1 - x0, y1 - y0), float(threshold))
            pts.append((cx, cy))
            edges.append(edge)
        raw = np.array(pts)
        d = raw[1] - raw[0]
        axis = 0 if abs(d[0]) >= abs(d[1]) else 1
        if raw[1, axis] < raw[0, axis]:
            raw = raw[::-1].copy()
        edge = max(edges)
        if not np.isfinite(raw).all():
            return Sample(False, "dots not found (no contrast at a dark blob)")
        und = cv.undistortPoints(raw.reshape(-1, 1, 2), self._k, self._d, None, None, self._k)
        dots = np.asarray(und, dtype=np.float64).reshape(2, 2)
        spacing = float(np.linalg.norm(dots[1] - dots[0]))
        if not (np.isfinite(dots).all() and spacing >= 1.0):
            return Sample(
                False,
                f"the dots' undistorted points are {spacing:.3g} px apart (not finite or under "
                "1 px: the calibration?)",
            )
        sample = Sample(True, "", raw_px=raw, dots_px=dots, spacing_px=spacing, edge_px=edge)
        if not edge <= s.max_edge_px:
            sample.ok = False
            sample.reason = f"dots blurred (edge {edge:.1f} px, limit {s.max_edge_px:g} px)"
        return sample

    def measure(self, frame: NDArray[np.uint8]) -> Sample:
        """One frame's displacement and strain against the reference; a bad sample with the
        reason when the dots are not found, blurred, their spacing changed or they jumped."""
        s = self.settings
        sample = self.find(frame)
        if not sample.ok:
            return sample
        if self._ref is None:
            axis = (sample.dots_px[1] - sample.dots_px[0]) / sample.spacing_px
            self._ref = (sample.dots_px[s.track].copy(), axis, sample.spacing_px)
        origin, axis, spacing = self._ref
        change = sample.spacing_px / spacing - 1.0
        if abs(change) > s.max_spacing_change:
            sample.ok = False
            sample.reason = (
                f"the dots' spacing changed by {change * 100:+.1f} % from the reference frame "
                f"(limit {s.max_spacing_change * 100:g} %)"
            )
            return sample
        sample.mm_per_px = s.spacing_mm / spacing
        disp = s.sign * float((sample.dots_px[s.track] - origin) @ axis) * sample.mm_per_px
        if self._last is not None and abs(disp - self._last) > s.max_jump_mm:
            sample.ok = False
            sample.reason = (
                f"the dot jumped {disp - self._last:+.3f} mm since the last good frame "
                f"(limit {s.max_jump_mm:g} mm)"
            )
            return sample
        self._last = disp
        sample.displacement_mm = disp
        sample.strain = disp / s.wire_length_mm
        return sample
