"""A camera's lens and sensor: the intrinsics (pixels), the distortion in OpenCV's order
(k1, k2, p1, p2, k3; thesis (2.34)), the sensor's size and a region of interest on it.

`THESIS_LENS` is the synthetic camera's default: the thesis's 1032 x 776 sensor (Dragonfly2)
with its Table 2.3 distortion and a focal length of 3400 px (15.79 mm on 4.65 um pixels), which
puts the marker at 150 px/mm when it is 22.67 mm from the lens (`MARKER_PX_PER_MM`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from smactl.camera.opencv import CameraError

#: The distortion coefficients' names in OpenCV's order.
DISTORTION_ORDER = ("k1", "k2", "p1", "p2", "k3")


@dataclass(frozen=True)
class Roi:
    """A region of interest: its origin (column x, row y) on the sensor and its size."""

    x: int
    y: int
    width: int
    height: int

    @classmethod
    def parse(cls, text: str) -> Roi:
        """`X,Y,W,H` (pixels) to a region; a `CameraError` saying the expected form otherwise."""
        parts = text.split(",")
        try:
            x, y, w, h = (int(p) for p in parts)
        except ValueError:
            raise CameraError(f"region {text!r}: expected X,Y,WIDTH,HEIGHT in pixels") from None
        if x < 0 or y < 0 or w < 8 or h < 8:
            raise CameraError(f"region {text!r}: origin >= 0 and size >= 8 x 8 pixels expected")
        return cls(x, y, w, h)

    def check_inside(self, width: int, height: int, what: str) -> None:
        """A `CameraError` unless the region lies inside a `width` x `height` image."""
        if self.x + self.width > width or self.y + self.height > height:
            raise CameraError(
                f"region {self.x},{self.y},{self.width},{self.height} does not fit in {what} "
                f"({width} x {height})"
            )


@dataclass(frozen=True)
class Lens:
    """Pinhole intrinsics in pixels, distortion (k1, k2, p1, p2, k3) and the image's size."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width: int = 1032
    height: int = 776

    @classmethod
    def from_arrays(
        cls, matrix: NDArray[np.float64], distortion: NDArray[np.float64], size: tuple[int, int]
    ) -> Lens:
        """From OpenCV's camera matrix, its distortion (k1, k2, p1, p2[, k3, ...]: the first
        five kept) and the image's (width, height)."""
        d = [float(v) for v in np.asarray(distortion, dtype=float).ravel()[:5]]
        d += [0.0] * (5 - len(d))
        m = np.asarray(matrix, dtype=float)
        return cls(
            float(m[0, 0]),
            float(m[1, 1]),
            float(m[0, 2]),
            float(m[1, 2]),
            k1=d[0],
            k2=d[1],
            p1=d[2],
            p2=d[3],
            k3=d[4],
            width=int(size[0]),
            height=int(size[1]),
        )

    def matrix(self) -> NDArray[np.float64]:
        """The 3 x 3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def distortion(self) -> NDArray[np.float64]:
        """The distortion coefficients in OpenCV's order (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    def shifted(self, roi: Roi) -> Lens:
        """The same lens seen from a region of interest: principal point moved to its origin."""
        return replace(
            self, cx=self.cx - roi.x, cy=self.cy - roi.y, width=roi.width, height=roi.height
        )

    def distort(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        """(2.34): ideal normalized coordinates to distorted pixels, shape (..., 2)."""
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)


#: The thesis's sensor and Table 2.3 distortion; fx = 3400 px, fy in Table 2.2's ratio; the
#: principal point a few pixels off the sensor's centre (Table 2.2's does not fit the sensor).
THESIS_LENS = Lens(
    fx=3400.0,
    fy=3400.0 * 15.782 / 15.791,
    cx=521.7,
    cy=384.2,
    k1=-0.26611,
    k2=0.00868,
    p1=0.00027,
    p2=0.00862,
    k3=0.08985,
)

#: The thesis's region of interest: 1032 x 250 rows in the middle of the 776-row sensor.
THESIS_ROI = Roi(0, 263, 1032, 250)

#: The marker's magnification with `THESIS_LENS` at `MARKER_DISTANCE_MM`.
MARKER_PX_PER_MM = 150.0
MARKER_DISTANCE_MM = THESIS_LENS.fx / MARKER_PX_PER_MM
