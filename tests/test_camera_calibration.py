"""Chessboard calibration (`smactl.camera.calibration`) on boards rendered by the synthetic
camera through the thesis's lens (Table 2.3 distortion, fx 3400 px), with blur and sensor noise:
real OpenCV corner detection and `calibrateCamera`, the refusals and the calibration file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from smactl.camera import CameraError
from smactl.camera.calibration import BoardSpec, calibrate, load_calibration
from smactl.camera.lens import THESIS_LENS
from smactl.camera.synthetic import Board, Effects, Pose, board_views, render_board

BOARD = Board()
SPEC = BoardSpec(BOARD.columns, BOARD.rows, BOARD.square_mm)
#: Blur and noise heavier than the default camera's.
ROUGH = Effects(blur_px=1.0, read_noise_dn=2.5, shot_noise=0.08)


@pytest.fixture(scope="module")
def views() -> list[tuple[str, np.ndarray]]:
    """24 rendered views (blurred, noisy), non-parallel, over the whole frame."""
    poses = board_views(BOARD, 24, seed=3)
    return [
        (f"view{k}.png", render_board(BOARD, p, effects=ROUGH, seed=k)) for k, p in enumerate(poses)
    ]


def test_rendered_boards_calibrate_to_the_rendered_lens(views) -> None:
    cal = calibrate(views, SPEC, holdout=4)
    true = THESIS_LENS
    assert cal.rms_px <= 0.2
    assert len(cal.views) == 20 and all(v.rms_px <= 0.2 for v in cal.views)
    # The held-out views, posed with the fitted lens: the higher terms judged where not fitted.
    assert len(cal.holdout) == 4 and all(v.rms_px <= 0.2 for v in cal.holdout)
    assert abs(cal.lens.fx / true.fx - 1) <= 0.02
    assert abs(cal.lens.fy / true.fy - 1) <= 0.02
    assert abs(cal.lens.cx - true.cx) < 15 and abs(cal.lens.cy - true.cy) < 15
    # k1 alone (k2, k3 held at 0; at fx 3400 px they are nearly collinear with k1).
    k1_only = calibrate(views[:20], SPEC, radial=1)
    assert abs(k1_only.lens.k1 / true.k1 - 1) <= 0.02
    assert abs(k1_only.lens.p2 - true.p2) < 1e-3


def test_views_without_the_board_are_named_and_too_few_refused(views) -> None:
    blank = np.full((776, 1032), 200, np.uint8)
    cal = calibrate([*views[:5], ("blank.png", blank)], SPEC)
    assert cal.rejected == [("blank.png", "board 6x4 not found")]
    with pytest.raises(CameraError, match=r"too few views: .* 3 view\(s\).*blank.png: board 6x4"):
        calibrate([*views[:3], ("blank.png", blank)], SPEC)
    with pytest.raises(CameraError, match="too few views"):
        calibrate(views[:5], SPEC, holdout=2)


def test_near_parallel_views_are_refused() -> None:
    # The board moved about the frame but never tilted: the focal length is not determined.
    poses = [
        Pose.from_angles((x, y, 40.0), 0.0, 0.0, rz)
        for x, y, rz in [(-3, -2, 0), (1, -2, 10), (-3, 1, -5), (0, 0, 3), (-1, 2, -8)]
    ]
    flat = [(f"flat{k}", render_board(BOARD, p, seed=k)) for k, p in enumerate(poses)]
    with pytest.raises(CameraError, match=r"near-parallel: .* normals spread over \d+\.\d deg"):
        calibrate(flat, SPEC)


def test_the_file_holds_the_lens_and_reads_back(views, tmp_path: Path) -> None:
    cal = calibrate(views[:8], SPEC)
    path = tmp_path / "cal.json"
    cal.save(path)
    data = json.loads(path.read_text())
    assert data["distortion_order"] == "k1 k2 p1 p2 k3"
    assert data["image_size"] == [1032, 776]
    assert data["date"].endswith("+00:00") and len(data["views"]) == 8
    back = load_calibration(path)
    assert back.lens == cal.lens and back.rms_px == cal.rms_px
    data["distortion"].pop("k3")
    path.write_text(json.dumps(data))
    with pytest.raises(CameraError, match=r"cal.json: distortion: k3 = None, a finite number"):
        load_calibration(path)
    path.write_text("{}")
    with pytest.raises(CameraError, match=r"cal.json: format None, expected"):
        load_calibration(path)


@pytest.mark.parametrize("text", ["6by4", "2x4", "6x"])
def test_a_bad_board_is_refused(text: str) -> None:
    with pytest.raises(CameraError, match=f"board {text!r}"):
        BoardSpec.parse(text, 1.0)
