"""The fuzzers' short seeded run (fuzz/README.md): each target a few hundred inputs with a fixed
seed, so CI sees the same inputs every time; the long runs (1e5 inputs a target) are
`fuzz/run.py`, by hand."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fuzz"))

from smactl_fuzz import NAMES, harness, target

#: Inputs per target: a few seconds each here.
INPUTS = {"protocol": 400, "config": 300, "model": 300, "trajectory": 300, "dbc": 500}
SEED = 20260


@pytest.mark.parametrize("name", NAMES)
def test_a_seeded_run_finds_no_crash(name):
    n = INPUTS.get(name, 300)
    report = harness.run(target(name), n, seed=SEED)
    assert not report.crashes, report.summary()
    assert report.inputs >= n
    assert sum(v for k, v in report.outcomes.items() if k != "crash") >= n


def test_a_crash_is_recorded_and_the_run_goes_on():
    """The harness itself: an escape is kept with its input and where it was raised, and the
    remaining inputs still run."""
    from hypothesis import strategies as st

    from smactl_fuzz.mutate import batches

    def check(x: int) -> str:
        if x % 3 == 0:
            raise KeyError(x)
        return "fine"

    t = harness.Target(
        name="self",
        doc="",
        strategy=lambda _: batches(st.integers(0, 10**6), lambda x, rng: rng.randrange(10**6)),
        make_check=lambda _: check,
    )
    report = harness.run(t, 320, seed=1)
    assert report.inputs == 320
    [crash] = report.crashes.values()
    assert crash.kind == "KeyError" and 50 < crash.count < 170
    assert report.outcomes["fine"] + crash.count == 320
