"""`smactl camera`: strain from a camera (thesis section 2.6, docs/camera.md): `calibrate`
(chessboard views to a calibration file), `measure` (the marker's displacement and strain per
frame), `check` (a PNG of what the camera sees and finds), `validate` (against a linear stage,
synthetic or recorded) and `render` (the synthetic camera's boards and stage frames).

OpenCV comes from the optional extra `camera` (`pip install 'smactl[camera]'`)."""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail, progress_bar

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from smactl.camera.marker import MarkerSettings


def _run(body: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """A command whose `CameraError` is printed as one line."""

    def run(args: argparse.Namespace) -> int:
        from smactl.camera import CameraError

        try:
            return body(args)
        except CameraError as e:
            fail(str(e))

    return run


def _read(path: str) -> NDArray[np.uint8]:
    """A grayscale image; a `CameraError` naming the file when it cannot be read."""
    from smactl.camera import CameraError
    from smactl.camera.opencv import cv2

    if not Path(path).is_file():
        raise CameraError(f"{path}: no such file")
    img = cv2().imread(path, cv2().IMREAD_GRAYSCALE)
    if img is None:
        raise CameraError(f"{path}: cannot be read as an image (PNG, JPEG, TIFF, BMP expected)")
    return img  # type: ignore[no-any-return]


def _write_image(path: Path, img: Any) -> None:
    from smactl.camera import CameraError
    from smactl.camera.opencv import cv2

    if not cv2().imwrite(str(path), img):
        raise CameraError(f"{path}: cannot write the image (a .png path in a writable folder?)")


def _out(path: str, force: bool) -> Path:
    out = Path(path)
    if out.exists() and not force:
        fail(f"{out}: exists (use --force to overwrite)")
    return out


def _calibrate(args: argparse.Namespace) -> int:
    from smactl.camera.calibration import BoardSpec, calibrate

    board = BoardSpec.parse(args.board, args.square)
    out = _out(args.out, args.force)
    views = [(p, _read(p)) for p in args.images]
    update, bar = progress_bar(len(args.images), "finding corners", not args.quiet)
    try:
        cal = calibrate(views, board, args.holdout, args.radial, update)
    finally:
        bar.close()
    print(cal.summary())
    try:
        cal.save(out)
    except OSError as e:
        fail(f"{out}: cannot write: {e.strerror or e}")
    print(f"calibration: {out}")
    return 0


def _settings(args: argparse.Namespace) -> tuple[Any, MarkerSettings]:
    from smactl.camera.calibration import load_calibration
    from smactl.camera.lens import Roi
    from smactl.camera.marker import MarkerSettings

    cal = load_calibration(Path(args.calibration))
    roi = Roi.parse(args.roi) if args.roi else Roi(0, 0, cal.lens.width, cal.lens.height)
    settings = MarkerSettings(
        roi,
        spacing_mm=args.spacing_mm,
        wire_length_mm=args.length_mm,
        track=args.track,
        sign=float(args.sign),
        max_edge_px=args.max_edge,
        max_jump_mm=args.max_jump,
    )
    return cal.lens, settings


def _measure(args: argparse.Namespace) -> int:
    from smactl.camera.marker import MarkerTracker

    lens, settings = _settings(args)
    tracker = MarkerTracker(lens, settings)
    out = _out(args.out, args.force) if args.out else None
    rows = []
    update, bar = progress_bar(len(args.images), "measuring", not args.quiet)
    try:
        for k, path in enumerate(args.images):
            s = tracker.measure(_read(path))
            rows.append((path, s))
            update(k + 1, len(args.images))
    finally:
        bar.close()
    good = [s.displacement_mm for _, s in rows if s.ok]
    for path, s in rows:
        if not s.ok:
            print(f"  {path}: bad sample: {s.reason}")
    if good:
        first = next(s for _, s in rows if s.ok)
        print(
            f"{len(good)} of {len(rows)} frames measured: displacement {min(good):+.4f} to "
            f"{max(good):+.4f} mm, strain {min(good) / settings.wire_length_mm:+.5f} to "
            f"{max(good) / settings.wire_length_mm:+.5f} (zero at the first good frame, "
            f"1 mm = {1.0 / first.mm_per_px:.2f} px)"
        )
    else:
        print(f"0 of {len(rows)} frames measured")
    if out is not None:
        try:
            with out.open("w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(
                    [
                        "frame",
                        "ok",
                        "displacement_mm",
                        "strain",
                        "dot0_x",
                        "dot0_y",
                        "dot1_x",
                        "dot1_y",
                        "reason",
                    ]
                )
                for path, s in rows:
                    w.writerow(
                        [
                            path,
                            int(s.ok),
                            f"{s.displacement_mm:.6f}",
                            f"{s.strain:.8f}",
                            *(f"{v:.4f}" for v in s.dots_px.ravel()),
                            s.reason,
                        ]
                    )
        except OSError as e:
            fail(f"{out}: cannot write: {e.strerror or e}")
        print(f"samples: {out}")
    return 0 if good else 1


def _check(args: argparse.Namespace) -> int:
    from smactl.camera.marker import MarkerTracker
    from smactl.camera.opencv import cv2

    cv = cv2()
    lens, settings = _settings(args)
    tracker = MarkerTracker(lens, settings)
    img = _read(args.image)
    sample = tracker.find(img)
    r = settings.roi
    canvas = cv.cvtColor(img, cv.COLOR_GRAY2BGR)
    ox, oy = (r.x, r.y) if img.shape == tracker.full_size else (0, 0)
    cv.rectangle(canvas, (ox, oy), (ox + r.width - 1, oy + r.height - 1), (255, 160, 0), 1)
    green, red = (0, 200, 0), (0, 0, 255)
    if sample.ok:
        pts = [(float(x) + ox, float(y) + oy) for x, y in sample.raw_px]
        for k, (x, y) in enumerate(pts):
            c = (round(x * 16), round(y * 16))
            colour = green if k == settings.track else (0, 200, 255)
            ring = max(8, round(0.2 * sample.spacing_px))
            cv.circle(canvas, c, ring * 16, colour, 1, cv.LINE_AA, 4)
            cv.drawMarker(canvas, (round(x), round(y)), colour, cv.MARKER_CROSS, 10, 1)
            cv.putText(
                canvas,
                f"dot {k}",
                (int(x) - 20, int(y) - ring - 6),
                cv.FONT_HERSHEY_SIMPLEX,
                0.45,
                colour,
                1,
                cv.LINE_AA,
            )
        (x0, y0), (x1, y1) = pts
        cv.line(canvas, (int(x0), int(y0) + 24), (int(x1), int(y1) + 24), green, 1)
        text = (
            f"{settings.spacing_mm:g} mm = {sample.spacing_px:.2f} px (undistorted); "
            f"edge {sample.edge_px:.1f} px; tracked: dot {settings.track}"
        )
        cv.putText(
            canvas, text, (ox + 6, oy + 16), cv.FONT_HERSHEY_SIMPLEX, 0.45, green, 1, cv.LINE_AA
        )
        print(text)
    else:
        cv.putText(
            canvas,
            sample.reason,
            (ox + 6, oy + 16),
            cv.FONT_HERSHEY_SIMPLEX,
            0.45,
            red,
            1,
            cv.LINE_AA,
        )
        print(f"bad sample: {sample.reason}")
    out = _out(args.out, args.force)
    _write_image(out, canvas)
    print(f"image: {out}")
    return 0 if sample.ok else 1


def _validate(args: argparse.Namespace) -> int:
    from smactl.camera import CameraError
    from smactl.camera.validate import SyntheticStage, logged_stage, plot, synthetic_stage

    out = _out(args.out, args.force)
    if args.stage:
        if not args.calibration:
            fail("--stage needs --calibration (the recorded camera's calibration file)")
        lens, settings = _settings(args)
        names, positions = _stage_csv(Path(args.stage))
        folder = Path(args.stage).parent
        update, bar = progress_bar(len(names), "measuring", not args.quiet)
        try:
            frames = [(n, _read(str(folder / n))) for n in names]
            result = logged_stage(frames, positions, lens, settings, update)
        finally:
            bar.close()
    else:
        try:
            tx, ty = (float(v) for v in args.tilt.split(","))
        except ValueError:
            raise CameraError(f"--tilt {args.tilt!r}: expected DEG_X,DEG_Y") from None
        stage = SyntheticStage(
            views=args.views,
            radial=args.radial,
            spacing_error=args.spacing_error,
            tilt_deg=(tx, ty),
            travel_mm=args.travel,
            cycles=args.cycles,
            steps=args.steps,
            seed=args.seed,
        )
        boards, bar1 = progress_bar(stage.views, "rendering boards", not args.quiet)
        frames_progress, bar2 = progress_bar(1, "stage frames", not args.quiet)
        try:
            result = synthetic_stage(stage, frames_progress, boards)
        finally:
            bar1.close()
            bar2.close()
    print(result.summary())
    plot(result, out)
    print(f"plot: {out}")
    if args.json:
        Path(args.json).write_text(json.dumps(result.figures(), indent=1) + "\n", encoding="utf-8")
    return 0


def _stage_csv(path: Path) -> tuple[list[str], list[float]]:
    """A stage log: a CSV with columns `frame` (image file, beside the CSV) and `stage_mm`."""
    from smactl.camera import CameraError

    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise CameraError(f"{path}: cannot read: {e.strerror or e}") from None
    names, positions = [], []
    for k, row in enumerate(rows, start=2):
        try:
            names.append(row["frame"])
            value = float(row["stage_mm"])
        except (KeyError, TypeError):
            raise CameraError(f"{path}: columns frame and stage_mm expected") from None
        except ValueError:
            raise CameraError(
                f"{path}: line {k}: stage_mm = {row['stage_mm']!r}, a number in mm expected"
            ) from None
        positions.append(value)
    if len(names) < 2:
        raise CameraError(f"{path}: {len(names)} row(s), at least 2 frames expected")
    return names, positions


def _render(args: argparse.Namespace) -> int:
    from smactl.camera.synthetic import Board, Marker, SyntheticCamera, board_views, render_board
    from smactl.camera.validate import stage_positions

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "boards":
        board = Board()
        poses = board_views(board, args.views, seed=args.seed)
        update, bar = progress_bar(len(poses), "rendering boards", not args.quiet)
        try:
            for k, pose in enumerate(poses):
                _write_image(out / f"board-{k:02d}.png", render_board(board, pose, seed=k))
                update(k + 1, len(poses))
        finally:
            bar.close()
        print(
            f"{len(poses)} boards ({board.columns}x{board.rows} inner corners, "
            f"{board.square_mm:g} mm squares) in {out}"
        )
        return 0
    camera = SyntheticCamera(Marker(spacing_mm=1.0 + args.spacing_error))
    positions = stage_positions(args.travel, args.cycles, args.steps)
    update, bar = progress_bar(len(positions), "rendering frames", not args.quiet)
    lines = ["frame,stage_mm"]
    try:
        for k, x in enumerate(positions):
            name = f"frame-{k:04d}.png"
            _write_image(out / name, camera.frame(float(x), seed=1000 + k))
            lines.append(f"{name},{x:.6f}")
            update(k + 1, len(positions))
    finally:
        bar.close()
    (out / "stage.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    r = camera.roi
    print(
        f"{len(positions)} frames ({r.width} x {r.height}, region {r.x},{r.y},{r.width},"
        f"{r.height}) and stage.csv in {out}"
    )
    return 0


def _marker_options(p: argparse.ArgumentParser, calibration_required: bool) -> None:
    p.add_argument(
        "--calibration",
        required=calibration_required,
        help="calibration file from `smactl camera calibrate`",
    )
    p.add_argument(
        "--roi",
        help="region of interest X,Y,WIDTH,HEIGHT on the calibrated sensor "
        "(default: the whole image; the thesis's: 0,263,1032,250)",
    )
    p.add_argument(
        "--spacing-mm", type=float, default=1.0, help="the dots' spacing as printed (default 1 mm)"
    )
    p.add_argument(
        "--length-mm",
        type=float,
        default=100.0,
        help="the wire's length: strain = displacement / length (default 100 mm)",
    )
    p.add_argument(
        "--track",
        type=int,
        default=0,
        choices=(0, 1),
        help="the dot tracked: 0 the left (or upper), 1 the other (default 0)",
    )
    p.add_argument(
        "--sign",
        type=int,
        default=1,
        choices=(1, -1),
        help="+1: strain grows as the dot moves from dot 0 towards dot 1 (default)",
    )
    p.add_argument(
        "--max-edge",
        type=float,
        default=3.0,
        help="a dot whose edge is wider than this (px) is blurred: a bad sample",
    )
    p.add_argument(
        "--max-jump",
        type=float,
        default=0.5,
        help="a move larger than this (mm) between good frames is a bad sample",
    )


def _stage_options(
    p: argparse.ArgumentParser, what: str, cycles: int, steps: int, spacing_error: float
) -> None:
    """The synthetic stage's motion and the marker's print error (defaults per command)."""
    p.add_argument("--travel", type=float, default=4.0, help=f"{what}: travel (mm, default 4)")
    p.add_argument(
        "--cycles", type=int, default=cycles, help=f"{what}: back-and-forth cycles ({cycles})"
    )
    p.add_argument("--steps", type=int, default=steps, help=f"{what}: frames a way ({steps})")
    p.add_argument(
        "--spacing-error",
        type=float,
        default=spacing_error,
        help=f"{what}: the printed spacing's relative error (default {spacing_error:g}: "
        f"{1 + spacing_error:g} mm printed, 1 mm assumed)",
    )


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true", help="overwrite the output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    """Adds `smactl camera calibrate|measure|check|validate|render`."""
    top = add_command(
        sub,
        "camera",
        description=__doc__.split("\n\n")[0].replace("\n", " "),
    )
    cmds = top.add_subparsers(dest="camera_command", metavar="CAMERA_COMMAND", required=True)

    p = cmds.add_parser(
        "calibrate",
        help="chessboard views to a calibration file",
        description="Finds the board's inner corners in each view (sub-pixel), "
        "fits the intrinsics and distortion (k1 k2 p1 p2 k3) with OpenCV, prints "
        "the reprojection error per view and overall and writes the calibration "
        "file. Views where the board is not found are named and left out; too "
        "few or near-parallel views are refused.",
    )
    p.add_argument("images", nargs="+", metavar="IMAGES", help="the board's views (full frames)")
    p.add_argument(
        "--board",
        default="6x4",
        help="inner corners, COLUMNSxROWS (OpenCV's pattern size; default 6x4)",
    )
    p.add_argument(
        "--square", type=float, required=True, metavar="MM", help="the board's square size (mm)"
    )
    p.add_argument("--out", required=True, metavar="CAL.json", help="the calibration file")
    p.add_argument(
        "--holdout",
        type=int,
        default=0,
        metavar="N",
        help="leave the last N good views out of the fit and score them with it",
    )
    p.add_argument(
        "--radial",
        type=int,
        default=3,
        choices=(1, 2, 3),
        help="radial terms fitted: 1 k1, 2 k1 k2, 3 k1 k2 k3 (default; the others "
        "held at 0: a narrow lens determines k2, k3 weakly)",
    )
    _common(p)
    p.set_defaults(func=_run(_calibrate))

    p = cmds.add_parser(
        "measure",
        help="the marker's displacement and strain in each frame",
        description="Finds the two dots in each frame's region of interest, "
        "undistorts them, takes the scale from their spacing at the first good "
        "frame and prints the tracked dot's displacement and the strain; bad "
        "samples (dots not found, blurred, jumped) are named with the reason.",
    )
    p.add_argument(
        "images",
        nargs="+",
        metavar="IMAGES",
        help="frames: the region's size, or the calibration's (cropped)",
    )
    _marker_options(p, True)
    p.add_argument("--out", metavar="CSV", help="write the per-frame samples to this CSV")
    _common(p)
    p.set_defaults(func=_run(_measure))

    p = cmds.add_parser(
        "check",
        help="a PNG of the region, the dots found and the scale",
        description="Draws the region of interest, the detected dots (the "
        "tracked one in green) and the scale on the frame; the reason in red "
        "when the dots are not found.",
    )
    p.add_argument("image", metavar="IMAGE", help="one frame")
    _marker_options(p, True)
    p.add_argument("--out", required=True, metavar="PNG", help="the annotated image")
    _common(p)
    p.set_defaults(func=_run(_check))

    p = cmds.add_parser(
        "validate",
        help="camera against a linear stage: RMS error and a plot",
        description="Without --stage: the synthetic bench (thesis geometry: "
        "1032 x 776 sensor, 1032 x 250 region, Table 2.3 lens, 150 px/mm): "
        "calibrates on rendered boards, renders the marker (printed with a "
        "spacing error, tilted) moved back and forth and measures it. With "
        "--stage: a recorded stage's frames and positions. Prints the RMS error, "
        "the slope and the residual; writes the plot.",
    )
    p.add_argument("--out", required=True, metavar="PNG", help="the plot")
    p.add_argument("--json", help="write the figures to this JSON file")
    p.add_argument(
        "--stage",
        metavar="CSV",
        help="a recorded stage: columns frame (image beside the CSV) and stage_mm",
    )
    _marker_options(p, False)
    _stage_options(p, "synthetic", 2, 20, 0.01)
    p.add_argument("--tilt", default="1,1", help="the marker's tilt DEG_X,DEG_Y (default 1,1)")
    p.add_argument("--views", type=int, default=24, help="rendered boards (default 24)")
    p.add_argument(
        "--radial",
        type=int,
        default=3,
        choices=(1, 2, 3),
        help="radial terms fitted on the rendered boards (default 3)",
    )
    p.add_argument("--seed", type=int, default=0, help="the boards' poses")
    _common(p)
    p.set_defaults(func=_run(_validate))

    p = cmds.add_parser(
        "render",
        help="the synthetic camera's boards or stage frames as PNGs",
        description="boards: chessboard views for `calibrate` (full 1032 x 776 "
        "frames, 6x4 inner corners, 1 mm squares); stage: the marker's region "
        "frames along a back-and-forth stage, with stage.csv for `validate`.",
    )
    p.add_argument("what", choices=("boards", "stage"))
    p.add_argument("--out", required=True, metavar="DIR", help="the folder (made if missing)")
    p.add_argument("--views", type=int, default=24, help="boards: how many (default 24)")
    p.add_argument("--seed", type=int, default=0, help="boards: the poses' seed")
    _stage_options(p, "stage", 1, 10, 0.0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run(_render))
