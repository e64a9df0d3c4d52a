"""The Rust neural Preisach model against the NumPy reference, and its hysteresis properties."""

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

import smactl
from smactl import _core

import reference as ref
from fixtures import synthetic_tables

temps = st.lists(st.floats(0.0, 160.0), min_size=1, max_size=80)


@st.composite
def tables(draw):
    n = draw(st.integers(2, 15))
    gaps = draw(st.lists(st.floats(0.5, 20.0), min_size=n - 1, max_size=n - 1))
    levels = [draw(st.floats(10.0, 60.0))]
    for g in gaps:
        levels.append(levels[-1] + g)
    w = st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7)
    foa = draw(st.lists(w, min_size=n, max_size=n))
    fod = draw(st.lists(w, min_size=n, max_size=n))
    return {"foa_levels": levels, "foa_weights": foa, "fod_levels": levels, "fod_weights": fod}


def close(a: float, b: float, rel: float = 1e-9) -> bool:
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


@given(tab=tables(), seq=temps, eps=st.sampled_from([0.0, 0.05, 1.0]))
def test_npm_matches_reference(tab, seq, eps):
    rust = _core.Npm(**tab, reversal_eps_c=eps, t0=seq[0])
    py = ref.Npm(**tab, reversal_eps_c=eps)
    py.reset(seq[0])
    for t in seq:
        a, b = rust.step(t), py.step(t)
        assert close(a, b), (t, a, b)
        # Memory stays the same too (temperatures bit-identical, outputs to tolerance).
        assert [e[0] for e in rust.memory()] == [e.t for e in py.mem.stack]


def test_run_equals_steps_and_releases_nothing_wrong():
    tab = synthetic_tables()
    seq = [25 + 100 * abs(math.sin(0.01 * k)) for k in range(2000)]
    a = _core.Npm(**tab, t0=seq[0])
    b = _core.Npm(**tab, t0=seq[0])
    assert a.run(seq) == [b.step(t) for t in seq]


@given(pre=temps, lo=st.floats(55.0, 75.0), span=st.floats(2.0, 25.0), after=st.floats(0.5, 20.0))
def test_wiping_out_forgets_closed_minor_loop(pre, lo, span, after):
    tab = synthetic_tables()
    hi = lo + span
    a = _core.Npm(**tab, t0=pre[0])
    b = _core.Npm(**tab, t0=pre[0])
    ya = a.run([*pre, lo - 10, hi, lo, hi + after])[-1]
    yb = b.run([*pre, lo - 10, hi + after])[-1]
    assert ya == yb
    assert a.memory() == b.memory()


@given(h1=temps, h2=temps, lo=st.floats(60.0, 70.0), hi=st.floats(75.0, 85.0))
def test_congruency(h1, h2, lo, hi):
    tab = synthetic_tables()

    def swing(hist):
        ys = _core.Npm(**tab, t0=hist[0]).run([*hist, 130.0, lo, hi, lo])
        return ys[-2] - ys[-3], ys[-1] - ys[-2]

    (a_up, a_down), (b_up, b_down) = swing(h1), swing(h2)
    assert abs(a_up - b_up) < 1e-12 and abs(a_down - b_down) < 1e-12


def test_memory_bounded_over_hours_of_random_input():
    """Four hours at 30 ms of a random walk with random reversals stays within capacity."""
    import numpy as np

    rng = np.random.default_rng(7)
    steps = int(4 * 3600 / 0.03)
    walk = np.cumsum(rng.normal(0.0, 0.4, steps))
    seq = 75.0 + 50.0 * np.sin(walk / 200.0) + rng.normal(0.0, 0.05, steps)
    npm = _core.Npm(**synthetic_tables(), t0=float(seq[0]))
    ys = npm.run(seq.tolist())
    assert len(npm.memory()) <= _core.MEMORY_CAPACITY
    assert all(math.isfinite(y) for y in ys)


def test_nonfinite_temperature_is_nan_and_keeps_memory():
    npm = _core.Npm(**synthetic_tables(), t0=30.0)
    npm.run([90.0, 60.0, 80.0])
    before = npm.snapshot()
    for bad in (math.nan, math.inf, -math.inf):
        assert math.isnan(npm.step(bad))
    assert npm.snapshot() == before


def test_snapshot_restore_continues_bit_for_bit():
    tab = synthetic_tables()
    a = _core.Npm(**tab, t0=30.0)
    a.run([100.0, 50.0, 90.0, 70.0])
    b = _core.Npm(**tab)
    b.restore(a.snapshot())
    rest = [75.0, 60.0, 110.0, 40.0, 41.0]
    assert a.run(rest) == b.run(rest)
    with pytest.raises(smactl.SmactlError, match="snapshot"):
        b.restore('{"base": "heating"}')


def test_bad_tables_are_refused_with_location():
    tab = synthetic_tables()
    tab["fod_weights"][4] = tab["fod_weights"][4][:6]
    with pytest.raises(smactl.SmactlError, match="7 weights"):
        _core.Npm(**tab)
    tab = synthetic_tables()
    tab["foa_levels"] = list(reversed(tab["foa_levels"]))
    with pytest.raises(smactl.SmactlError, match=r"foa\.levels must increase"):
        _core.Npm(**tab)
    tab = synthetic_tables()
    tab["foa_weights"][2][1] = math.nan
    with pytest.raises(smactl.SmactlError, match=r"foa\.weights\[2\]\[1\]"):
        _core.Npm(**tab)


def _model_dict() -> dict:
    tab = synthetic_tables()

    def curves(levels, weights):
        return [
            {"level_c": lv, "weights": w, "rms": 1e-4, "samples": 100}
            for lv, w in zip(levels, weights, strict=True)
        ]

    return {
        "format": "smactl-model",
        "version": 1,
        "thermal": json.loads(smactl.ThermalParams.thesis().to_json()),
        "foa": {"curves": curves(tab["foa_levels"], tab["foa_weights"])},
        "fod": {"curves": curves(tab["fod_levels"], tab["fod_weights"])},
        "provenance": {"source": "test"},
    }


def test_model_file_roundtrip_and_errors():
    m = _core.Model.from_json(json.dumps(_model_dict()))
    assert m.shape == (13, 13)
    again = _core.Model.from_json(m.to_json())
    assert again.to_json() == m.to_json()
    npm = m.npm(t0=25.0)
    ref_npm = _core.Npm(**synthetic_tables(), t0=25.0)
    seq = [25.0, 90.0, 60.0, 120.0]
    assert npm.run(seq) == ref_npm.run(seq)

    bad = _model_dict()
    bad["version"] = 2
    with pytest.raises(smactl.SmactlError, match="version"):
        _core.Model.from_json(json.dumps(bad))
    bad = _model_dict()
    bad["fod"]["curves"][3]["weights"] = [1.0] * 6
    with pytest.raises(smactl.SmactlError, match=r"fod\.curves\[3\]\.weights"):
        _core.Model.from_json(json.dumps(bad))
    bad = _model_dict()
    bad["foa"]["curves"][1]["extra"] = 1
    with pytest.raises(smactl.SmactlError, match="extra"):
        _core.Model.from_json(json.dumps(bad))
    with pytest.raises(smactl.SmactlError, match=r"NaN|expected value"):
        _core.Model.from_json(json.dumps(_model_dict()).replace('"rms": 0.0001', '"rms": NaN', 1))
