"""Calibration from chessboard views (thesis section 2.6): the inner corners found and refined
to sub-pixel (`cornerSubPix`), `calibrateCamera` to the intrinsics and the distortion
(k1, k2, p1, p2, k3), the reprojection error per view and overall, and the calibration file.

Refused with the reason: fewer than `MIN_VIEWS` views where the board is found, and views whose
boards are all near-parallel (their normals spread less than `MIN_SPREAD_DEG`: the focal
length is then not determined). Views where the board is not found are named and left out.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smactl.camera.lens import DISTORTION_ORDER, Lens
from smactl.camera.opencv import CameraError, cv2

#: At least this many views with the board found.
MIN_VIEWS = 4
#: The boards' normals must spread over at least this angle (degrees).
MIN_SPREAD_DEG = 10.0
#: The calibration file's format tag.
FORMAT = "smactl-camera-calibration/1"


@dataclass(frozen=True)
class BoardSpec:
    """The board: inner corners (columns x rows, OpenCV's pattern size) and its square (mm)."""

    columns: int
    rows: int
    square_mm: float

    @classmethod
    def parse(cls, text: str, square_mm: float) -> BoardSpec:
        """`6x4` and a square size to a spec; a `CameraError` saying what was expected."""
        try:
            c, r = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise CameraError(
                f"board {text!r}: expected COLUMNSxROWS of inner corners, e.g. 6x4"
            ) from None
        if c < 3 or r < 3:
            raise CameraError(f"board {text!r}: at least 3 x 3 inner corners expected")
        if not (math.isfinite(square_mm) and square_mm > 0):
            raise CameraError(f"square {square_mm}: a positive size in mm expected")
        return cls(c, r, square_mm)

    def object_points(self) -> NDArray[np.float32]:
        """The inner corners on the board (mm, z = 0) in OpenCV's order."""
        j, i = np.mgrid[0 : self.rows, 0 : self.columns]
        pts = np.stack([i.ravel(), j.ravel(), np.zeros(i.size)], axis=-1) * self.square_mm
        return np.asarray(pts, dtype=np.float32)


def find_corners(gray: NDArray[np.uint8], board: BoardSpec) -> NDArray[np.float32] | None:
    """The board's inner corners refined to sub-pixel (n x 2), or None where it is not found."""
    cv = cv2()
    flags = cv.CALIB_CB_ADAPTIVE_THRESH | cv.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv.findChessboardCorners(gray, (board.columns, board.rows), flags=flags)
    if not found:
        return None
    pts = corners.reshape(-1, 2)
    grid = pts.reshape(board.rows, board.columns, 2)
    step = min(
        float(np.linalg.norm(np.diff(grid, axis=1), axis=-1).min()),
        float(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min()),
    )
    half = int(max(3, min(15, step * 0.3)))
    criteria = (cv.TERM_CRITERIA_EPS | cv.TERM_CRITERIA_COUNT, 100, 1e-4)
    refined = cv.cornerSubPix(gray, corners, (half, half), (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float32).reshape(-1, 2)


@dataclass
class ViewError:
    """One view's reprojection error (px, RMS over its corners)."""

    name: str
    rms_px: float


@dataclass
class Calibration:
    """A camera calibration: the lens (intrinsics, distortion, image size) and how it was got."""

    lens: Lens
    rms_px: float
    views: list[ViewError]
    rejected: list[tuple[str, str]] = field(default_factory=list)
    holdout: list[ViewError] = field(default_factory=list)
    board: BoardSpec | None = None
    date: str = ""
    spread_deg: float = float("nan")

    def to_json(self) -> dict[str, Any]:
        """The calibration file's content."""
        lens = self.lens
        return {
            "format": FORMAT,
            "date": self.date,
            "image_size": [lens.width, lens.height],
            "camera_matrix": lens.matrix().tolist(),
            "distortion": dict(zip(DISTORTION_ORDER, lens.distortion().tolist(), strict=True)),
            "distortion_order": " ".join(DISTORTION_ORDER),
            "rms_px": self.rms_px,
            "views": [{"name": v.name, "rms_px": v.rms_px} for v in self.views],
            "rejected": [{"name": n, "reason": r} for n, r in self.rejected],
            "holdout": [{"name": v.name, "rms_px": v.rms_px} for v in self.holdout],
            "board": None
            if self.board is None
            else {
                "inner_corners": [self.board.columns, self.board.rows],
                "square_mm": self.board.square_mm,
            },
            "normals_spread_deg": self.spread_deg if math.isfinite(self.spread_deg) else None,
        }

    def save(self, path: Path) -> None:
        """Writes the calibration file (JSON)."""
        path.write_text(json.dumps(self.to_json(), indent=1, allow_nan=False) + "\n", "utf-8")

    def summary(self) -> str:
        """Per view and overall reprojection errors, the intrinsics and distortion."""
        lines = [f"  {v.name}: reprojection RMS {v.rms_px:.3f} px" for v in self.views]
        lines += [f"  {n}: left out ({r})" for n, r in self.rejected]
        lines += [
            f"  {v.name} (held out): reprojection RMS {v.rms_px:.3f} px" for v in self.holdout
        ]
        k = self.lens
        lines.append(
            f"overall reprojection RMS {self.rms_px:.3f} px over {len(self.views)} views "
            f"(normals spread {self.spread_deg:.1f} deg)"
        )
        lines.append(f"fx {k.fx:.2f} fy {k.fy:.2f} cx {k.cx:.2f} cy {k.cy:.2f} px")
        lines.append(
            "distortion "
            + " ".join(
                f"{n} {v:+.5f}" for n, v in zip(DISTORTION_ORDER, k.distortion(), strict=True)
            )
        )
        return "\n".join(lines)


def _spread_deg(rvecs: Sequence[Any]) -> float:
    """The largest angle between two views' board normals (degrees)."""
    cv = cv2()
    normals = np.array([cv.Rodrigues(np.asarray(r))[0][:, 2] for r in rvecs])
    cos = np.clip(normals @ normals.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


def _view_rms(obj: Any, img: Any, rvec: Any, tvec: Any, lens: Lens) -> float:
    cv = cv2()
    proj, _ = cv.projectPoints(obj, rvec, tvec, lens.matrix(), lens.distortion())
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def calibrate(
    views: Sequence[tuple[str, NDArray[np.uint8]]],
    board: BoardSpec,
    holdout: int = 0,
    radial: int = 3,
    progress: Callable[[int, int], None] | None = None,
) -> Calibration:
    """Calibrates from named grayscale views; the last `holdout` usable views are left out of
    the fit and scored with it (their pose solved with the fitted lens); `radial`: how many
    radial terms are fitted (1: k1; 2: k1, k2; 3: k1, k2, k3, OpenCV's full model), the others
    held at 0. A `CameraError` with the reason when the views cannot determine the lens."""
    cv = cv2()
    if radial not in (1, 2, 3):
        raise CameraError(f"radial terms {radial}: 1, 2 or 3 expected")
    flags = {1: cv.CALIB_FIX_K2 | cv.CALIB_FIX_K3, 2: cv.CALIB_FIX_K3, 3: 0}[radial]
    if not views:
        raise CameraError("no views given")
    size = views[0][1].shape[::-1]
    found: list[tuple[str, NDArray[np.float32]]] = []
    rejected: list[tuple[str, str]] = []
    for k, (name, gray) in enumerate(views):
        if gray.shape[::-1] != size:
            rejected.append(
                (name, f"size {gray.shape[1]} x {gray.shape[0]}, not {size[0]} x {size[1]}")
            )
        else:
            corners = find_corners(gray, board)
            if corners is None:
                rejected.append((name, f"board {board.columns}x{board.rows} not found"))
            else:
                found.append((name, corners))
        if progress is not None:
            progress(k + 1, len(views))
    held = found[len(found) - holdout :] if holdout > 0 else []
    fit = found[: len(found) - len(held)]
    if len(fit) < MIN_VIEWS:
        named = "; ".join(f"{n}: {r}" for n, r in rejected)
        raise CameraError(
            f"too few views: the board was found in {len(fit)} view(s) to fit"
            f"{f' ({len(held)} held out)' if held else ''}, at least {MIN_VIEWS} needed"
            + (f" (left out: {named})" if named else "")
        )
    obj = board.object_points()
    rms, k, d, rvecs, tvecs = cv.calibrateCamera(
        [obj] * len(fit), [c for _, c in fit], size, None, None, flags=flags
    )
    d = np.asarray(d).ravel()
    lens = Lens.from_arrays(k, d, (int(size[0]), int(size[1])))
    spread = _spread_deg(rvecs)
    if spread < MIN_SPREAD_DEG:
        raise CameraError(
            f"the views are near-parallel: the board's normals spread over {spread:.1f} deg, "
            f"at least {MIN_SPREAD_DEG:.0f} deg needed (tilt the board differently between "
            "views, not only move it), or the focal length is not determined"
        )
    errors = [
        ViewError(n, _view_rms(obj, c, r, t, lens))
        for (n, c), r, t in zip(fit, rvecs, tvecs, strict=True)
    ]
    scored = []
    for n, c in held:
        _, r, t = cv.solvePnP(obj, c, lens.matrix(), lens.distortion())
        scored.append(ViewError(n, _view_rms(obj, c, r, t, lens)))
    date = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    return Calibration(lens, float(rms), errors, rejected, scored, board, date, spread)


#: The largest magnitude a calibration file's number may have (pixels, coefficients).
LIMIT = 1e6


def _number(data: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    """`data[key]` as a finite float within +-`LIMIT` (`default` when absent and given)."""
    value: Any = data.get(key)
    if value is None and default is not None:
        return default
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if not number or not abs(value) <= LIMIT:  # not: NaN too; a huge int compares fine
        raise CameraError(
            f"{where}: {key} = {value!r:.40}, a finite number within +-{LIMIT:g} expected"
        )
    return float(value)


def load_calibration(path: Path) -> Calibration:
    """Reads a calibration file; a `CameraError` naming the file and the key when it is not one."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise CameraError(f"{path}: cannot read: {e.strerror or e}") from None
    except (ValueError, RecursionError) as e:
        raise CameraError(f"{path}: not JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CameraError(
            f"{path}: format {got!r}, expected {FORMAT!r} (a `smactl camera calibrate` file)"
        )
    where = str(path)
    size = data.get("image_size")
    if not (
        isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 100_000 for v in size)
    ):
        raise CameraError(f"{where}: image_size = {size!r}, [WIDTH, HEIGHT] in pixels expected")
    m = data.get("camera_matrix")
    try:
        k = np.array(m, dtype=float)
    except (TypeError, ValueError, OverflowError):
        k = np.zeros(0)
    if (
        k.shape != (3, 3)
        or not (np.abs(k) <= LIMIT).all()
        or k[0, 0] < 1.0
        or k[1, 1] < 1.0
        or k[2, 2] != 1.0
    ):
        raise CameraError(
            f"{where}: camera_matrix = {m!r:.80}, a 3 x 3 matrix with fx, fy >= 1 px, "
            f"entries within +-{LIMIT:g} and 1 at the corner expected"
        )
    dist = data.get("distortion")
    if not isinstance(dist, dict):
        raise CameraError(
            f"{where}: distortion = {dist!r}, an object with {', '.join(DISTORTION_ORDER)} expected"
        )
    coeffs = [_number(dist, n, f"{where}: distortion") for n in DISTORTION_ORDER]
    lens = Lens.from_arrays(k, np.array(coeffs), (size[0], size[1]))
    views = data.get("views", [])
    if not isinstance(views, list) or not all(isinstance(v, dict) for v in views):
        raise CameraError(f"{where}: views = {views!r:.60}, a list of {{name, rms_px}} expected")
    return Calibration(
        lens,
        _number(data, "rms_px", where),
        [ViewError(str(v.get("name")), _number(v, "rms_px", f"{where}: views")) for v in views],
        date=str(data.get("date", "")),
        spread_deg=_number(data, "normals_spread_deg", where, math.nan),
    )
