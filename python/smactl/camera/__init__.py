"""Strain from a camera (thesis section 2.6): chessboard calibration, the marker of two dots
tracked in a region of interest, a synthetic camera that renders both, and the validation
against a linear stage. docs/camera.md says how to use it.

Parts, each importing only those listed after it: `validate` (the linear-stage check) |
`capture` (frames from a device, file or folder measured on their own thread) |
`synthetic` (the renderer), `marker` (the per-frame measurement), `calibration` (board views to
a calibration file), `lens` (intrinsics, distortion, region of interest), `opencv` (the lazy
OpenCV import and `CameraError`).

OpenCV comes from the optional extra `camera` (`pip install 'smactl[camera]'`); it is imported
on first use, never by importing this package.

May import: nothing else of smactl (a pure layer at the bottom, beside the analysis helpers).
"""

from smactl.camera.opencv import CameraError

__all__ = ["CameraError"]
