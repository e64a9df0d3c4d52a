"""`smactl.importing.resample`: the input averaged over each period it was applied and the output
interpolated at the period's time, held against a direct computation; gaps and NaNs marked,
never interpolated over; and a position made a strain (`strain_map`) against its formula."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from smactl.importing import strain_map
from smactl.importing.resample import Series, interpolate, period_average


def _direct_average(s: Series, start: float, ts: float) -> float:
    """The held signal's mean over [start, start + ts), one piece at a time."""
    ends = [*s.t[1:].tolist(), s.end]
    if start < s.t[0] or start + ts > ends[-1]:
        return math.nan
    total = 0.0
    for t0, t1, v in zip(s.t.tolist(), ends, s.v.tolist(), strict=True):
        overlap = min(t1, start + ts) - max(t0, start)
        if overlap <= 0.0:
            continue
        if not math.isfinite(v) or t1 - t0 > s.max_gap:
            return math.nan
        total += v * overlap
    return total / ts


def _direct_value(s: Series, x: float) -> float:
    """The linear interpolation at x, only between two valid samples less than a gap apart."""
    t, v = s.t.tolist(), s.v.tolist()
    if x in t and math.isfinite(v[t.index(x)]):
        return v[t.index(x)]
    for i in range(len(t) - 1):
        if t[i] <= x < t[i + 1]:
            if t[i + 1] - t[i] > s.max_gap or not (math.isfinite(v[i]) and math.isfinite(v[i + 1])):
                return math.nan
            return v[i] + (x - t[i]) / (t[i + 1] - t[i]) * (v[i + 1] - v[i])
    return math.nan


@st.composite
def series(draw: st.DrawFn) -> Series:
    n = draw(st.integers(2, 25))
    steps = draw(st.lists(st.floats(1e-3, 0.05), min_size=n - 1, max_size=n - 1))
    t0 = draw(st.floats(-5.0, 5.0))
    t = t0 + np.concatenate(([0.0], np.cumsum(steps)))
    values = draw(
        st.lists(
            st.one_of(st.floats(-10.0, 10.0), st.just(math.nan)), min_size=n, max_size=n
        ).filter(lambda vs: sum(map(math.isfinite, vs)) >= 1)
    )
    gap = draw(st.one_of(st.none(), st.floats(1e-3, 0.1)))
    return Series.of(t, np.array(values), gap)


@given(series(), st.floats(1e-3, 0.1), st.lists(st.floats(-0.2, 1.0), min_size=1, max_size=8))
def test_the_period_average_is_the_held_signals_mean_over_the_period(s, ts, where):
    starts = s.t[0] + np.array(where) * (s.end - s.t[0])
    got = period_average(s, starts, ts)
    want = np.array([_direct_average(s, a, ts) for a in starts.tolist()])
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.allclose(got[~np.isnan(got)], want[~np.isnan(want)], rtol=1e-9, atol=1e-9)


@given(series(), st.lists(st.floats(-0.1, 1.1), min_size=1, max_size=8))
def test_the_output_is_interpolated_linearly_and_never_across_a_gap_or_nan(s, where):
    times = s.t[0] + np.array(where) * (s.t[-1] - s.t[0])
    times = np.append(times, s.t[[0, -1]])
    got = interpolate(s, times)
    want = np.array([_direct_value(s, x) for x in times.tolist()])
    assert np.array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(got)
    assert np.allclose(got[ok], want[ok], rtol=1e-12, atol=1e-12)
    # Where every sample is valid and no interval is a gap, it is NumPy's own interpolation.
    if np.all(np.isfinite(s.v)) and np.all(np.diff(s.t) <= s.max_gap):
        inside = (times >= s.t[0]) & (times <= s.t[-1])
        assert np.allclose(got[inside], np.interp(times[inside], s.t, s.v), atol=1e-12)


def test_a_1_khz_duty_averaged_onto_30_ms_periods_is_each_periods_mean():
    t = np.arange(3000) * 1e-3
    duty = np.round(np.random.default_rng(1).uniform(0, 0.3, t.size), 3)
    s = Series.of(t, duty)
    starts = 0.03 * np.arange(99)
    got = period_average(s, starts, 0.03)
    want = duty[: 99 * 30].reshape(99, 30).mean(axis=1)
    assert np.max(np.abs(got - want)) < 1e-12


def test_a_nan_input_sample_spoils_only_the_periods_it_was_applied_in():
    t = np.arange(300) * 1e-3
    v = np.ones(300)
    v[95] = math.nan  # applied 95-96 ms: period 3 (90-120 ms)
    got = period_average(Series.of(t, v), 0.03 * np.arange(9), 0.03)
    assert np.isnan(got[3])
    assert np.allclose(got[[0, 1, 2, 4, 5, 6, 7, 8]], 1.0, rtol=0, atol=1e-12)


def test_a_gap_in_the_output_is_marked_not_bridged():
    t = np.concatenate((np.arange(0, 1, 0.01), np.arange(1.5, 2.5, 0.01)))
    v = np.sin(t)
    got = interpolate(Series.of(t, v), np.arange(0, 2.4, 0.03))
    times = np.arange(0, 2.4, 0.03)
    in_gap = (times > 0.99 + 1e-9) & (times < 1.5)
    assert np.all(np.isnan(got[in_gap]))
    assert np.all(np.isfinite(got[~in_gap]))
    assert np.max(np.abs(got[~in_gap] - np.sin(times[~in_gap]))) < 2e-5


@given(
    st.sampled_from(["m", "mm", "um"]),
    st.floats(0.1, 10.0),
    st.floats(-0.05, 0.05),
    st.sampled_from([1, -1]),
    st.floats(0.01, 2.0),
    st.lists(st.floats(-100.0, 100.0), min_size=1, max_size=20),
)
def test_position_to_strain_is_sign_scale_offset_over_the_gauge_length(
    unit, scale, offset, sign, length, xs
):
    from smactl.importing.mapping import OutputSpec
    from smactl.importing.units import OUTPUT_UNITS

    spec = OutputSpec.model_validate(
        {
            "column": "x",
            "quantity": "position",
            "unit": unit,
            "scale": scale,
            "offset_m": offset,
            "sign": sign,
            "gauge_length_m": length,
        }
    )
    a, b = strain_map(spec)
    x = np.array(xs)
    direct = sign * (scale * x * OUTPUT_UNITS["position"][unit] + offset) / length
    assert np.allclose(a * x + b, direct, rtol=1e-12, atol=1e-15)
