"""`smactl camera` end to end: rendered boards calibrated to a file, a rendered stage measured,
checked (the PNG read back) and validated (synthetic and recorded), and the one-line errors.
The CLI's `main` runs in this process (its start-up costs 2-3 s a subprocess); the errors and
the missing-OpenCV message are checked in real subprocesses."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from daemon_helpers import smactl as smactl_process
from smactl.cli import main

ROI = "0,263,1032,250"


def smactl(*args: str) -> subprocess.CompletedProcess[str]:
    """`smactl ARGS` through the CLI's `main` here, its output captured."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as e:
            code = int(e.code or 0)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Rendered boards calibrated into cal.json, and a rendered stage (1.2 mm, 4 steps a way)."""
    d = tmp_path_factory.mktemp("camera")
    r = smactl("camera", "render", "boards", "--out", str(d / "boards"), "--views", "8", "--quiet")
    assert r.returncode == 0, r.stderr
    r = smactl(
        "camera",
        "render",
        "stage",
        "--out",
        str(d / "stage"),
        "--travel",
        "1.2",
        "--steps",
        "4",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert "9 frames (1032 x 250, region 0,263,1032,250)" in r.stdout
    boards = sorted(str(p) for p in (d / "boards").glob("*.png"))
    r = smactl(
        "camera", "calibrate", *boards, "--square", "1", "--out", str(d / "cal.json"), "--quiet"
    )
    assert r.returncode == 0, r.stderr
    assert "overall reprojection RMS 0.0" in r.stdout and "board-07.png: reprojection" in r.stdout
    return d


def test_measure_writes_the_samples(bench: Path) -> None:
    frames = sorted(str(p) for p in (bench / "stage").glob("frame-*.png"))
    out = bench / "samples.csv"
    r = smactl(
        "camera",
        "measure",
        *frames,
        "--calibration",
        str(bench / "cal.json"),
        "--roi",
        ROI,
        "--length-mm",
        "50",
        "--out",
        str(out),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert "9 of 9 frames measured" in r.stdout
    rows = list(csv.DictReader(out.open()))
    stage = [float(row["stage_mm"]) for row in csv.DictReader((bench / "stage/stage.csv").open())]
    for row, x in zip(rows, stage, strict=True):
        assert row["ok"] == "1"
        assert float(row["displacement_mm"]) == pytest.approx(x, abs=2e-3)
        assert float(row["strain"]) == pytest.approx(x / 50, abs=4e-5)


def test_check_draws_the_dots(bench: Path) -> None:
    import cv2

    out = bench / "check.png"
    frame = bench / "stage/frame-0002.png"
    args = ("--calibration", str(bench / "cal.json"), "--roi", ROI, "--out", str(out))
    r = smactl("camera", "check", str(frame), *args)
    assert r.returncode == 0, r.stderr
    assert float(r.stdout.split()[3]) == pytest.approx(150.0, abs=0.2)
    assert "px (undistorted)" in r.stdout and "tracked: dot 0" in r.stdout
    img = cv2.imread(str(out))
    assert img.shape == (250, 1032, 3)
    raw = cv2.imread(str(frame))
    assert (img != raw).any(axis=2).sum() > 500  # the drawing is there
    blank = bench / "blank.png"
    cv2.imwrite(str(blank), raw * 0 + 200)
    r = smactl("camera", "check", str(blank), *args, "--force")
    assert r.returncode == 1 and "bad sample: dots not found" in r.stdout


def test_validate_synthetic_and_recorded(bench: Path) -> None:
    out = bench / "val.png"
    js = bench / "val.json"
    r = smactl(
        "camera",
        "validate",
        "--out",
        str(out),
        "--json",
        str(js),
        "--views",
        "8",
        "--steps",
        "4",
        "--cycles",
        "1",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert "marker printed 1.010 mm apart (1 mm assumed), tilted 1 / 1 deg" in r.stdout
    # The rendered sensor noise through the centroids: far below the systematic error.
    line = next(x for x in r.stdout.splitlines() if x.startswith("frame-to-frame noise"))
    assert 1e-6 < float(line.split(": ")[1].split()[0]) < 1e-3
    f = json.loads(js.read_text())
    # The 1 % print error over 4 mm is most of it; the tilt's perspective is the residual.
    assert 0.005 < f["rms_mm"] < 0.03 and f["residual_rms_mm"] < 0.003
    assert 0.985 < f["slope"] < 0.995 and f["bad_samples"] == 0
    assert out.stat().st_size > 10_000
    r = smactl(
        "camera",
        "validate",
        "--stage",
        str(bench / "stage/stage.csv"),
        "--calibration",
        str(bench / "cal.json"),
        "--roi",
        ROI,
        "--out",
        str(bench / "rec.png"),
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert "RMS error 0.000" in r.stdout


def test_errors_are_one_line(bench: Path, tmp_path: Path) -> None:
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    r = smactl_process(
        "camera", "calibrate", str(junk), "--square", "1", "--out", str(tmp_path / "c")
    )
    assert r.returncode == 2
    assert (
        r.stderr
        == f"smactl: error: {junk}: cannot be read as an image (PNG, JPEG, TIFF, BMP expected)\n"
    )
    r = smactl("camera", "measure", str(junk), "--calibration", str(junk))
    assert r.returncode == 2 and "not JSON" in r.stderr and "Traceback" not in r.stderr
    r = smactl(
        "camera",
        "calibrate",
        str(bench / "stage/frame-0000.png"),
        "--square",
        "1",
        "--out",
        str(tmp_path / "c.json"),
        "--quiet",
    )
    assert (
        r.returncode == 2
        and "too few views" in r.stderr
        and "frame-0000.png: board 6x4 not found" in r.stderr
    )
    # Without OpenCV (its import made to fail, here): the extra named.
    from smactl.camera import opencv

    saved = sys.modules.get("cv2")
    opencv.cv2.cache_clear()
    sys.modules["cv2"] = None  # type: ignore[assignment]
    try:
        r = smactl("camera", "check", str(junk), "--calibration", "x", "--out", "y")
    finally:
        sys.modules["cv2"] = saved  # type: ignore[assignment]
        opencv.cv2.cache_clear()
    assert r.returncode == 2
    assert "install the extra with `pip install 'smactl[camera]'`" in r.stderr
