"""Target `camera`: a calibration file through `smactl.camera.calibration.load_calibration`
and, when it loads, a marker tracker on it measuring a rendered frame.

What must hold for any file: the only error of the loader and of the tracker's construction is
`CameraError`; a file that is not JSON gets no word of it back (its canary); a frame measured
with an accepted calibration is a sample (good, or bad with a reason), never an exception, and a
good one's displacement is finite.

Inputs: a valid calibration file (the synthetic camera's lens) mutated as a document
(`mutate.mutate_doc`) or damaged byte by byte; and arbitrary bytes.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np
from hypothesis import strategies as st

from smactl.camera import CameraError
from smactl.camera.calibration import Calibration, load_calibration
from smactl.camera.lens import THESIS_LENS, THESIS_ROI
from smactl.camera.marker import MarkerSettings, MarkerTracker
from smactl.camera.synthetic import SyntheticCamera
from smactl_fuzz.harness import Target, expect, load_file
from smactl_fuzz.mutate import batches, dumps, json_variant

CANARY = "hunter2canary"


@dataclass(frozen=True)
class Setup:
    """The folder the file is written in, the valid document and two rendered frames."""

    folder: Path
    doc: dict[str, Any]
    frames: tuple[np.ndarray, np.ndarray]


@contextmanager
def setup() -> Iterator[Setup]:
    """A temporary folder, a valid calibration file and the frames."""
    with TemporaryDirectory(prefix="smactl-fuzz-camera-") as tmp:
        d = Path(tmp)
        Calibration(THESIS_LENS, 0.03, []).save(d / "valid.json")
        camera = SyntheticCamera()
        frames = (camera.frame(0.0), camera.frame(0.3, seed=1))
        yield Setup(d, json.loads((d / "valid.json").read_text()), frames)


def _variant(data: bytes, rng: random.Random) -> bytes:
    return json_variant(data, rng, CANARY)


def make_check(s: Setup) -> Any:
    """The check of one file's bytes (see the module doc)."""
    path = s.folder / "cal.json"

    def check(data: bytes) -> str:
        cal = load_file(path, data, load_calibration, CameraError, CANARY)
        if cal is None:
            return "refused"
        try:
            tracker = MarkerTracker(cal.lens, MarkerSettings(THESIS_ROI))
        except CameraError:
            return "accepted, region refused"
        samples = [tracker.measure(f) for f in s.frames]
        for m in samples:
            expect(m.ok or bool(m.reason), "a bad sample without a reason")
            expect(not m.ok or math.isfinite(m.displacement_mm), f"good but {m.displacement_mm}")
        return "accepted, measured" if samples[-1].ok else "accepted, bad sample"

    return check


def target() -> Target:
    """The `camera` target."""

    def strategy(s: Setup) -> st.SearchStrategy[list[Any]]:
        base = st.one_of(
            st.just(s.doc).map(lambda d: dumps(d).encode()),
            st.binary(max_size=300),
        )
        return batches(base, _variant)

    return Target(
        name="camera", doc=__doc__ or "", strategy=strategy, make_check=make_check, setup=setup
    )
