"""Cost of one marker frame at the thesis's 1032 x 250 region, side by side with the raw
threshold step alone (the least any pipeline pays): `MarkerTracker.measure` (bin, Otsu,
components, two sub-pixel centroids, undistortion, displacement) on rendered frames.

    python benches/bench_camera.py [--repeat 500]

The issue's budget: 2 ms a frame (docs/camera.md has the figures).
"""

from __future__ import annotations

import argparse
import timeit

import cv2

from smactl.camera.lens import THESIS_LENS, THESIS_ROI
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.synthetic import SyntheticCamera


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=500)
    n = ap.parse_args().repeat
    camera = SyntheticCamera()
    frames = [camera.frame(0.04 * k, seed=k) for k in range(50)]
    tracker = MarkerTracker(THESIS_LENS, MarkerSettings(THESIS_ROI, max_jump_mm=10.0))
    it = iter(range(10**9))

    def measure() -> None:
        sample = tracker.measure(frames[next(it) % len(frames)])
        assert sample.ok, sample.reason

    def threshold() -> None:
        cv2.threshold(frames[next(it) % len(frames)], 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)

    for name, fn in (("raw Otsu threshold (full region)", threshold), ("measure", measure)):
        best = min(timeit.repeat(fn, number=n, repeat=5)) / n
        print(f"{name}: {best * 1e3:.3f} ms/frame (best of 5 x {n})")


if __name__ == "__main__":
    main()
