"""The marker measurement (`smactl.camera.marker`) on frames rendered by the synthetic camera
(`smactl.camera.synthetic`): sub-pixel centroids against the rendered dots' centres, the
displacement through the true lens, the frame cropped to the region, and the bad samples."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.camera import CameraError
from smactl.camera.lens import THESIS_LENS, THESIS_ROI, Roi
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.synthetic import Effects, Marker, SyntheticCamera

CAMERA = SyntheticCamera()
SETTINGS = MarkerSettings(THESIS_ROI)


@settings(max_examples=25)
@given(x=st.floats(0.0, 4.0), seed=st.integers(0, 2**16))
def test_centroids_land_on_the_rendered_dots(x: float, seed: int) -> None:
    s = MarkerTracker(THESIS_LENS, SETTINGS).find(CAMERA.frame(x, seed=seed))
    assert s.ok, s.reason
    # Blur 0.8 px, read noise 1.5 DN, shot noise: the centroid within 0.05 px of the truth.
    assert np.abs(s.raw_px - CAMERA.dot_pixels(x)).max() < 0.05
    # Undistorted with the true lens, the spacing is 150 px/mm at the marker's distance.
    assert s.spacing_px == pytest.approx(150.0, abs=0.1)


@settings(max_examples=20)
@given(
    x=st.floats(0.0, 4.0),
    gain=st.floats(0.6, 1.15),
    gradient=st.floats(-0.3, 0.3),
    seed=st.integers(0, 2**16),
)
def test_displacement_through_the_true_lens_under_changing_light(
    x: float, gain: float, gradient: float, seed: int
) -> None:
    tracker = MarkerTracker(THESIS_LENS, SETTINGS)
    assert tracker.measure(CAMERA.frame(0.0, seed=seed + 1)).displacement_mm == 0.0
    light = Effects(gain=gain, gradient=gradient)
    tracker.settings = MarkerSettings(THESIS_ROI, max_jump_mm=10.0)
    s = tracker.measure(CAMERA.frame(x, seed=seed, effects=light))
    assert s.ok, s.reason
    assert s.displacement_mm == pytest.approx(x, abs=2e-3)
    assert s.strain == pytest.approx(s.displacement_mm / 100.0)


def test_without_undistortion_the_edges_of_the_field_are_wrong() -> None:
    # The same frames measured with the distortion ignored: the lens's 1-2 px at the field's
    # edges show (the undistortion is what the 1e-3 mm above is owed to).
    lens = THESIS_LENS
    from dataclasses import replace

    flat = replace(lens, k1=0.0, k2=0.0, k3=0.0, p1=0.0, p2=0.0)
    errors = []
    for which in (lens, flat):
        tracker = MarkerTracker(which, MarkerSettings(THESIS_ROI, max_jump_mm=10.0))
        tracker.measure(CAMERA.frame(0.0))
        errors.append(abs(tracker.measure(CAMERA.frame(4.0)).displacement_mm - 4.0))
    assert errors[0] < 2e-3 < 5e-3 < errors[1]


def test_a_full_frame_is_cropped_to_the_region() -> None:
    full = SyntheticCamera(roi=Roi(0, 0, 1032, 776))
    s = MarkerTracker(THESIS_LENS, SETTINGS).find(full.frame(1.5))
    roi = MarkerTracker(THESIS_LENS, SETTINGS).find(CAMERA.frame(1.5))
    assert s.ok and np.abs(s.raw_px - roi.raw_px).max() < 0.05


def test_bad_samples_are_nan_with_the_reason() -> None:
    tracker = MarkerTracker(THESIS_LENS, SETTINGS)
    blank = np.full((250, 1032), 210, np.uint8)
    s = tracker.measure(blank)
    assert not s.ok and np.isnan(s.displacement_mm) and s.reason.startswith("dots not found")
    s = tracker.measure(CAMERA.frame(1.0, effects=Effects(blur_px=4.0)))
    assert not s.ok and s.reason.startswith("dots blurred (edge ")
    assert tracker.measure(CAMERA.frame(1.0)).ok  # the reference
    s = tracker.measure(CAMERA.frame(2.0))
    assert not s.ok and np.isnan(s.strain)
    assert s.reason == "the dot jumped +1.000 mm since the last good frame (limit 0.5 mm)"
    assert tracker.measure(CAMERA.frame(1.3)).ok
    s = tracker.measure(np.zeros((100, 100), np.uint8))
    assert not s.ok and "is neither the region (1032 x 250)" in s.reason
    one = SyntheticCamera(Marker(start_mm=-6.0))  # dot 0 out of the field
    s = tracker.measure(one.frame(0.0))
    assert not s.ok and s.reason.startswith("dots not found")


def test_bad_settings_are_refused() -> None:
    with pytest.raises(CameraError, match=r"marker wire_length_mm = 0\.0"):
        MarkerSettings(THESIS_ROI, wire_length_mm=0.0)
    with pytest.raises(CameraError, match=r"region 0,600,1032,250 does not fit"):
        MarkerTracker(THESIS_LENS, MarkerSettings(Roi(0, 600, 1032, 250)))
    with pytest.raises(CameraError, match="expected X,Y,WIDTH,HEIGHT"):
        Roi.parse("0,1,2")
