"""The synthetic camera: frames of the marker (two dots on white paper) on a slide, and
chessboard views for calibration, rendered through a distorted lens (`smactl.camera.lens`)
with blur, sensor noise and illumination as options.

Each pixel's ray is the lens's distortion inverted at the pixel's centre (cached per lens and
region); the ray meets the scene's plane; the plane's pattern is box-filtered over the pixel's
footprint on the plane (exact edges, sub-pixel positions without supersampling); then the
optics' Gaussian blur, the illumination (a gain and a left-to-right gradient), the sensor's
shot and read noise, and 8-bit quantisation.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from smactl.camera.lens import MARKER_DISTANCE_MM, THESIS_LENS, THESIS_ROI, Lens, Roi
from smactl.camera.opencv import cv2

Array = NDArray[np.float64]

#: Reflectances of the printed black and of the paper.
BLACK = 0.06
WHITE = 0.90


@dataclass(frozen=True)
class Effects:
    """What happens between the scene and the 8-bit frame.

    `blur_px`: the optics' Gaussian sigma (pixels, 0: none); `exposure`: the paper's level as a
    fraction of full scale; `gain` and `gradient`: the illumination (gradient: the relative
    change from the left edge to the right one); `read_noise_dn` and `shot_noise`: the sensor's
    noise (variance read^2 + shot * level, in DN); `seed`: the noise's."""

    blur_px: float = 0.8
    exposure: float = 0.85
    gain: float = 1.0
    gradient: float = 0.0
    read_noise_dn: float = 1.5
    shot_noise: float = 0.05

    @classmethod
    def ideal(cls) -> Effects:
        """No blur, no noise, even light."""
        return cls(blur_px=0.0, read_noise_dn=0.0, shot_noise=0.0)


@dataclass(frozen=True)
class Pose:
    """A plane's pose in the camera's frame: its origin (mm) and the rotation whose columns are
    the plane's a, b axes and its normal."""

    rotation: tuple[tuple[float, ...], ...]
    origin: tuple[float, float, float]

    @classmethod
    def from_angles(
        cls, origin: tuple[float, float, float], rx_deg: float, ry_deg: float, rz_deg: float = 0.0
    ) -> Pose:
        """The plane facing the camera, turned by rx about x, ry about y and rz about z (deg)."""
        rx, ry, rz = (math.radians(v) for v in (rx_deg, ry_deg, rz_deg))
        cx, sx, cy, sy, cz, sz = (
            math.cos(rx),
            math.sin(rx),
            math.cos(ry),
            math.sin(ry),
            math.cos(rz),
            math.sin(rz),
        )
        mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        r = mx @ my @ mz
        return cls(tuple(tuple(float(v) for v in row) for row in r), origin)

    def matrix(self) -> Array:
        """The rotation as a 3 x 3 array."""
        return np.array(self.rotation, dtype=float)


@functools.lru_cache(maxsize=8)
def _rays(lens: Lens, roi: Roi) -> tuple[Array, Array]:
    """The ideal normalized coordinates (x, y) of each pixel centre of `roi`, each (h, w)."""
    cv = cv2()
    u, v = np.meshgrid(
        np.arange(roi.x, roi.x + roi.width, dtype=float),
        np.arange(roi.y, roi.y + roi.height, dtype=float),
    )
    pts = np.stack([u.ravel(), v.ravel()], axis=-1).reshape(-1, 1, 2)
    criteria = (cv.TERM_CRITERIA_COUNT | cv.TERM_CRITERIA_EPS, 100, 1e-12)
    ideal = cv.undistortPointsIter(pts, lens.matrix(), lens.distortion(), None, None, criteria)
    xy = ideal.reshape(roi.height, roi.width, 2)
    return xy[..., 0].copy(), xy[..., 1].copy()


@functools.lru_cache(maxsize=4)
def _plane_coords(
    lens: Lens, roi: Roi, pose: Pose, window: tuple[int, int, int, int] | None = None
) -> tuple[Array, Array, Array]:
    """Each pixel's ray met with the plane: its plane coordinates (a, b) and the side of the
    pixel's footprint there (mm); `window` (rows y0:y1, columns x0:x1 of the region): only
    those pixels."""
    x, y = _rays(lens, roi)
    if window is not None:
        y0, y1, x0, x1 = window
        x, y = x[y0:y1, x0:x1], y[y0:y1, x0:x1]
    r = pose.matrix()
    t = np.array(pose.origin)
    n = r[:, 2]
    s = float(n @ t) / (n[0] * x + n[1] * y + n[2])
    px, py, pz = s * x - t[0], s * y - t[1], s - t[2]
    a = r[0, 0] * px + r[1, 0] * py + r[2, 0] * pz
    b = r[0, 1] * px + r[1, 1] * py + r[2, 1] * pz
    da_v, da_u = np.gradient(a)
    db_v, db_u = np.gradient(b)
    side = np.sqrt(np.abs(da_u * db_v - da_v * db_u))
    return a, b, side


def _tri(q: Array, period: float) -> Array:
    """The integral of the square wave (+1 on even cells of size `period`, -1 on odd)."""
    m = np.mod(q / period, 2.0)
    return period * (1.0 - np.abs(m - 1.0))


def _box(q: Array, lo: float, hi: float, width: Array, period: float | None) -> Array:
    """The indicator of [lo, hi] (times the square wave of `period` if given) box-filtered over
    `width`: the difference of its integral across the box."""
    w = np.maximum(width, 1e-12)
    q0, q1 = np.clip(q - w / 2, lo, hi), np.clip(q + w / 2, lo, hi)
    if period is None:
        return (q1 - q0) / w
    return (_tri(q1, period) - _tri(q0, period)) / w


def _expose(reflectance: Array, effects: Effects, rng: np.random.Generator) -> NDArray[np.uint8]:
    """Blur, illumination, sensor noise and quantisation of a reflectance image."""
    cv = cv2()
    img = reflectance.astype(np.float32)
    if effects.blur_px > 0:
        img = cv.GaussianBlur(img, (0, 0), effects.blur_px, borderType=cv.BORDER_REPLICATE)
    w = img.shape[1]
    light = effects.gain * (1.0 + effects.gradient * (np.arange(w) / max(w - 1, 1) - 0.5))
    level = img * (255.0 * effects.exposure) * light[None, :].astype(np.float32)
    var = effects.read_noise_dn**2 + effects.shot_noise * np.maximum(level, 0.0)
    if effects.read_noise_dn > 0 or effects.shot_noise > 0:
        level = level + rng.standard_normal(level.shape, dtype=np.float32) * np.sqrt(var)
    return np.asarray(np.clip(np.rint(level), 0, 255), dtype=np.uint8)


@dataclass(frozen=True)
class Board:
    """A chessboard: its inner corners (columns x rows, OpenCV's pattern size) and square (mm).
    Printed with a white margin of one square around the squares."""

    columns: int = 6
    rows: int = 4
    square_mm: float = 1.0

    def corners(self) -> Array:
        """The inner corners on the board's plane (mm, z = 0), OpenCV's order: row by row."""
        j, i = np.mgrid[0 : self.rows, 0 : self.columns]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=-1)
        return pts.astype(np.float64) * self.square_mm


def render_board(
    board: Board,
    pose: Pose,
    lens: Lens = THESIS_LENS,
    effects: Effects = Effects(),
    seed: int = 0,
    background: float = 0.35,
) -> NDArray[np.uint8]:
    """A full frame of `board` at `pose` (its first inner corner at the pose's origin). Only
    the pixels around the board's outline are traced; the rest is background."""
    full = Roi(0, 0, lens.width, lens.height)
    sq = board.square_mm
    uv = _project(_outline(board), pose, lens)
    pad = 4 + 4 * effects.blur_px
    x0, y0 = (max(int(v - pad), 0) for v in uv.min(axis=0))
    x1 = min(int(uv[:, 0].max() + pad) + 1, lens.width)
    y1 = min(int(uv[:, 1].max() + pad) + 1, lens.height)
    refl = np.full((lens.height, lens.width), background)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return _expose(refl, effects, np.random.default_rng(seed))
    a, b, side = _plane_coords(lens, full, pose, (y0, y1, x0, x1))
    a_lo, a_hi, b_lo, b_hi = -sq, board.columns * sq, -sq, board.rows * sq
    # Even cells black, box-filtered exactly (the filter is separable in a and b):
    # ink = box(inside_a inside_b (1 + wave_a wave_b) / 2).
    ink = 0.5 * (
        _box(a, a_lo, a_hi, side, None) * _box(b, b_lo, b_hi, side, None)
        + _box(a, a_lo, a_hi, side, sq) * _box(b, b_lo, b_hi, side, sq)
    )
    paper = _box(a, a_lo - sq, a_hi + sq, side, None) * _box(b, b_lo - sq, b_hi + sq, side, None)
    pattern = WHITE + (BLACK - WHITE) * ink
    refl[y0:y1, x0:x1] = background + (pattern - background) * paper
    return _expose(refl, effects, np.random.default_rng(seed))


def _outline(board: Board) -> Array:
    """The board's paper corners (mm, z = 0)."""
    sq = board.square_mm
    lo, hx, hy = -2 * sq, (board.columns + 1) * sq, (board.rows + 1) * sq
    return np.array([[lo, lo, 0.0], [hx, lo, 0.0], [hx, hy, 0.0], [lo, hy, 0.0]])


def _project(points: Array, pose: Pose, lens: Lens) -> Array:
    """Plane points (mm) to distorted pixels, n x 2."""
    cv = cv2()
    rvec, _ = cv.Rodrigues(pose.matrix())
    img, _ = cv.projectPoints(points, rvec, np.array(pose.origin), lens.matrix(), lens.distortion())
    return np.asarray(img, dtype=np.float64).reshape(-1, 2)


def board_views(
    board: Board, count: int, lens: Lens = THESIS_LENS, seed: int = 0, margin_px: float = 12.0
) -> list[Pose]:
    """`count` non-parallel poses of `board` spread over the frame (tilts of 15-40 degrees
    about varied axes, the whole board with its margin inside the frame), from `seed`."""
    rng = np.random.default_rng(seed)
    sq = board.square_mm
    outline = _outline(board)
    centre = np.array([(board.columns - 1) * sq / 2, (board.rows - 1) * sq / 2, 0.0])
    poses: list[Pose] = []
    for _ in range(count * 200):
        if len(poses) == count:
            break
        span_px = rng.uniform(0.35, 0.6) * lens.width
        z = lens.fx * (board.columns + 3) * sq / span_px
        tilt = rng.uniform(15.0, 40.0)
        axis = rng.uniform(0.0, 2 * math.pi)
        target = rng.uniform([0.08, 0.08], [0.92, 0.92]) * (lens.width, lens.height)
        ray = np.array([(target[0] - lens.cx) / lens.fx, (target[1] - lens.cy) / lens.fy, 1.0])
        trial = Pose.from_angles(
            (0.0, 0.0, 0.0),
            tilt * math.sin(axis),
            tilt * math.cos(axis),
            rng.uniform(-25.0, 25.0),
        )
        origin = ray * z - trial.matrix() @ centre
        pose = Pose(trial.rotation, (float(origin[0]), float(origin[1]), float(origin[2])))
        uv = _project(outline, pose, lens)
        inside = (uv >= margin_px).all() and (
            uv < (lens.width - margin_px, lens.height - margin_px)
        ).all()
        if inside:
            poses.append(pose)
    return poses


@dataclass(frozen=True)
class Marker:
    """The marker: two dots printed `spacing_mm` apart (the true spacing, whatever the nominal
    one), `dot_mm` across, on white paper on the slide; the slide's axis along the dots.

    The paper is `distance_mm` from the lens and tilted by `tilt_deg` (about the image's x and
    y axes); `start_mm`: dot 0's place on the slide's axis at stage position 0, from the point
    the axis passes in front of the lens; `row`: the sensor row the axis is aimed at."""

    spacing_mm: float = 1.0
    dot_mm: float = 0.3
    distance_mm: float = MARKER_DISTANCE_MM
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    start_mm: float = -2.6
    row: float = THESIS_ROI.y + THESIS_ROI.height / 2

    def pose(self, lens: Lens) -> Pose:
        """The paper's pose: its a axis the slide's, its origin on the aimed-at row."""
        y = (self.row - lens.cy) / lens.fy * self.distance_mm
        return Pose.from_angles((0.0, y, self.distance_mm), self.tilt_deg[0], self.tilt_deg[1])


@dataclass(frozen=True)
class SyntheticCamera:
    """The marker seen through a lens in a region of interest: `frame(position_mm)` renders
    the slide at a stage position (mm along its axis)."""

    marker: Marker = field(default_factory=Marker)
    lens: Lens = THESIS_LENS
    roi: Roi = THESIS_ROI
    effects: Effects = field(default_factory=Effects)

    def frame(
        self, position_mm: float, seed: int = 0, effects: Effects | None = None
    ) -> NDArray[np.uint8]:
        """The region-of-interest frame with the slide at `position_mm` (8-bit, h x w)."""
        m = self.marker
        a, b, side = _plane_coords(self.lens, self.roi, m.pose(self.lens))
        radius = m.dot_mm / 2
        ink = np.zeros_like(a)
        for centre in (m.start_mm + position_mm, m.start_mm + position_mm + m.spacing_mm):
            d = np.hypot(a - centre, b)
            ink = np.maximum(ink, np.clip(0.5 - (d - radius) / side, 0.0, 1.0))
        refl = WHITE + (BLACK - WHITE) * ink
        return _expose(refl, effects or self.effects, np.random.default_rng(seed))

    def dot_pixels(self, position_mm: float) -> Array:
        """Where the dots' centres fall on the region (distorted pixels), 2 x 2: the truth."""
        m = self.marker
        pose = m.pose(self.lens)
        r = pose.matrix()
        pts = np.array(
            [
                np.array(pose.origin) + r[:, 0] * (m.start_mm + position_mm + k * m.spacing_mm)
                for k in (0, 1)
            ]
        )
        lens = self.lens.shifted(self.roi)
        return lens.distort(pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2])
