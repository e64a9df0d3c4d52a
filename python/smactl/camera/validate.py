"""Validation like the thesis's (section 2.6, Figure 2.10): a linear stage moved back and forth
with the marker on it, the camera's displacement against the stage's; the RMS error, the
largest, the slope of camera against stage and the residual once that slope is taken out.

On the synthetic stage the pipeline uses the calibration it fitted from rendered boards (never
the rendered lens), and the marker is printed with an error in its spacing and mounted with a
small tilt, so the figure counts what a bench would get wrong.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from smactl.camera.calibration import BoardSpec, Calibration, calibrate
from smactl.camera.lens import THESIS_LENS, THESIS_ROI, Lens
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.opencv import CameraError
from smactl.camera.synthetic import (
    Board,
    Effects,
    Marker,
    SyntheticCamera,
    board_views,
    render_board,
)

Array = NDArray[np.float64]
Progress = Callable[[int, int], None]


@dataclass
class StageResult:
    """The stage's positions and the camera's displacements (NaN for a bad sample, its reason
    in `bad`), both mm from the reference frame."""

    stage_mm: Array
    camera_mm: Array
    bad: list[tuple[int, str]] = field(default_factory=list)
    calibration: Calibration | None = None
    notes: list[str] = field(default_factory=list)

    def error_mm(self) -> Array:
        """Camera minus stage (mm), NaN at bad samples."""
        return self.camera_mm - self.stage_mm

    def figures(self) -> dict[str, float]:
        """RMS and largest error, the slope of camera on stage and the residual's RMS after it."""
        ok = np.isfinite(self.camera_mm)
        if ok.sum() < 2:
            raise CameraError(f"only {int(ok.sum())} good sample(s): no figure to give")
        e = self.error_mm()[ok]
        s, c = self.stage_mm[ok], self.camera_mm[ok]
        if np.ptp(s) <= 0:
            raise CameraError(
                f"the {int(ok.sum())} good samples are all at one stage position: no slope to fit "
                f"(bad: {'; '.join(r for _, r in self.bad[:3])})"
            )
        slope, icpt = np.polyfit(s, c, 1)
        resid = c - (slope * s + icpt)
        return {
            "rms_mm": float(np.sqrt(np.mean(e**2))),
            "max_mm": float(np.abs(e).max()),
            "slope": float(slope),
            "residual_rms_mm": float(np.sqrt(np.mean(resid**2))),
            "samples": float(len(self.stage_mm)),
            "bad_samples": float(len(self.bad)),
        }

    def summary(self) -> str:
        """The figures as lines of text."""
        f = self.figures()
        lines = [*self.notes]
        lines.append(
            f"camera against stage over {int(f['samples'])} frames ({int(f['bad_samples'])} bad): "
            f"RMS error {f['rms_mm']:.4f} mm, max {f['max_mm']:.4f} mm"
        )
        lines.append(
            f"slope {f['slope']:.5f} (scale error {(f['slope'] - 1) * 100:+.2f} %); residual "
            f"after the slope RMS {f['residual_rms_mm']:.4f} mm"
        )
        lines += [f"  frame {k}: {reason}" for k, reason in self.bad[:10]]
        return "\n".join(lines)


def stage_positions(travel_mm: float, cycles: int, steps: int) -> Array:
    """Back and forth: 0 to `travel_mm` and back, `cycles` times, `steps` frames a way."""
    if not (math.isfinite(travel_mm) and travel_mm > 0) or cycles < 1 or steps < 2:
        raise CameraError(
            f"stage travel {travel_mm} mm, {cycles} cycle(s), {steps} steps: a positive travel, "
            "at least 1 cycle and 2 steps expected"
        )
    leg = np.linspace(0.0, travel_mm, steps + 1)
    way = np.concatenate([leg[:-1], leg[::-1][:-1]])
    return np.append(np.tile(way, cycles), 0.0)


@dataclass(frozen=True)
class SyntheticStage:
    """The synthetic bench: the lens rendered, the boards for its calibration, the marker as
    printed and mounted, the stage's motion and the frames' effects.

    `spacing_error`: the printed spacing's relative error (the pipeline assumes the nominal
    1 mm); `tilt_deg`: the marker's tilt about the image's x and y axes; `light_swing`: the
    illumination's gain varies by this much (relative) over the run, with a gradient of half
    that across the frame."""

    lens: Lens = THESIS_LENS
    views: int = 24
    board: Board = field(default_factory=Board)
    radial: int = 3
    spacing_error: float = 0.01
    tilt_deg: tuple[float, float] = (1.0, 1.0)
    travel_mm: float = 4.0
    cycles: int = 2
    steps: int = 20
    effects: Effects = field(default_factory=Effects)
    light_swing: float = 0.2
    seed: int = 0


def _calibrate_rendered(stage: SyntheticStage, progress: Progress | None) -> Calibration:
    poses = board_views(stage.board, stage.views, stage.lens, stage.seed)
    views = []
    for k, pose in enumerate(poses):
        views.append((f"board {k}", render_board(stage.board, pose, stage.lens, stage.effects, k)))
        if progress is not None:
            progress(k + 1, len(poses))
    b = stage.board
    return calibrate(views, BoardSpec(b.columns, b.rows, b.square_mm), radial=stage.radial)


def synthetic_stage(
    stage: SyntheticStage = SyntheticStage(),
    progress: Progress | None = None,
    board_progress: Progress | None = None,
) -> StageResult:
    """Runs the synthetic bench: calibrates on rendered boards, renders the marker along the
    stage's motion and measures it with that calibration."""
    cal = _calibrate_rendered(stage, board_progress)
    marker = Marker(spacing_mm=1.0 + stage.spacing_error, tilt_deg=stage.tilt_deg)
    camera = SyntheticCamera(marker, stage.lens, THESIS_ROI, stage.effects)
    positions = stage_positions(stage.travel_mm, stage.cycles, stage.steps)
    # The stage's steps are known: a jump is one larger than two of them.
    jump = max(0.5, 2.0 * stage.travel_mm / stage.steps)
    tracker = MarkerTracker(cal.lens, MarkerSettings(THESIS_ROI, max_jump_mm=jump))
    measured = np.full(len(positions), np.nan)
    bad: list[tuple[int, str]] = []
    base = stage.effects
    for k, x in enumerate(positions):
        phase = 2 * math.pi * k / len(positions)
        light = replace(
            base,
            gain=base.gain * (1.0 + 0.5 * stage.light_swing * math.sin(phase)),
            gradient=0.5 * stage.light_swing * math.cos(phase),
        )
        sample = tracker.measure(camera.frame(float(x), seed=1000 + k, effects=light))
        if sample.ok:
            measured[k] = sample.displacement_mm
        else:
            bad.append((k, sample.reason))
        if progress is not None:
            progress(k + 1, len(positions))
    noise = frame_noise_mm(camera, tracker, float(positions[-1]), 30)
    t = stage.lens
    c = cal.lens
    notes = [
        f"calibration from {len(cal.views)} rendered boards: reprojection RMS {cal.rms_px:.3f} px; "
        f"fx {c.fx:.1f} ({(c.fx / t.fx - 1) * 100:+.2f} %), fy {c.fy:.1f} "
        f"({(c.fy / t.fy - 1) * 100:+.2f} %), k1 {c.k1:+.4f} ({(c.k1 / t.k1 - 1) * 100:+.1f} %) "
        "against the rendered lens",
        f"marker printed {1 + stage.spacing_error:.3f} mm apart (1 mm assumed), tilted "
        f"{stage.tilt_deg[0]:g} / {stage.tilt_deg[1]:g} deg; stage 0-{stage.travel_mm:g} mm, "
        f"{stage.cycles} cycle(s)",
        f"frame-to-frame noise at the stage's rest: {noise:.2e} mm RMS over 30 frames "
        f"({noise / 100.0:.1e} strain on a 100 mm wire)",
    ]
    return StageResult(positions, measured, bad, cal, notes)


def frame_noise_mm(
    camera: SyntheticCamera, tracker: MarkerTracker, position_mm: float, frames: int
) -> float:
    """The displacement's frame-to-frame noise (mm RMS) at a fixed stage position: `frames`
    frames with fresh sensor noise each, measured against the tracker's reference."""
    values = []
    for k in range(frames):
        sample = tracker.measure(camera.frame(position_mm, seed=50_000 + k))
        if sample.ok:
            values.append(sample.displacement_mm)
    if len(values) < 2:
        raise CameraError(f"only {len(values)} good frame(s) at {position_mm} mm: no noise figure")
    return float(np.std(values, ddof=1))


def logged_stage(
    frames: Sequence[tuple[str, NDArray[np.uint8]]],
    stage_mm: Sequence[float],
    lens: Lens,
    settings: MarkerSettings,
    progress: Progress | None = None,
) -> StageResult:
    """A user's recorded stage: each frame with the stage's position (mm; zeroed at the first
    frame, as the camera is)."""
    if len(frames) != len(stage_mm):
        raise CameraError(f"{len(frames)} frames but {len(stage_mm)} stage positions")
    tracker = MarkerTracker(lens, settings)
    stage = np.asarray(stage_mm, dtype=float)
    stage = stage - stage[0]
    measured = np.full(len(frames), np.nan)
    bad: list[tuple[int, str]] = []
    for k, (name, img) in enumerate(frames):
        sample = tracker.measure(img)
        if sample.ok:
            measured[k] = sample.displacement_mm
        else:
            bad.append((k, f"{name}: {sample.reason}"))
        if progress is not None:
            progress(k + 1, len(frames))
    return StageResult(stage, measured, bad)


def plot(result: StageResult, out: Path, title: str = "camera against linear stage") -> None:
    """A PNG: the stage and the camera over the frames, and the residual (um)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    k = np.arange(len(result.stage_mm))
    top.plot(k, result.stage_mm, "-", color="0.4", label="stage")
    top.plot(k, result.camera_mm, ".", color="C0", label="camera")
    top.set_ylabel("displacement (mm)")
    top.legend(loc="upper right")
    f = result.figures()
    top.set_title(f"{title}: RMS {f['rms_mm'] * 1e3:.1f} um, max {f['max_mm'] * 1e3:.1f} um")
    bottom.plot(k, result.error_mm() * 1e3, ".-", color="C3")
    bottom.axhline(0.0, color="0.6", lw=0.8)
    bottom.set_ylabel("camera - stage (um)")
    bottom.set_xlabel("frame")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
