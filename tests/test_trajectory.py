"""Trajectory generators: pure functions of time, checked with hypothesis."""

import itertools
import math
import os
import time

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from smactl.loop.trajectory import (
    MAX_FILE_BYTES,
    MIN_DWELL_S,
    Ramp,
    Sine,
    Step,
    Table,
    TrajectoryError,
    parse_trajectory,
)

val = st.floats(-0.1, 0.1, allow_nan=False)
pos = st.floats(1e-3, 100.0)
tau = st.one_of(
    st.floats(-10.0, 1e4, allow_nan=False), st.just(math.nan), st.just(math.inf), st.just(-math.inf)
)
steps = st.builds(
    Step,
    levels=st.lists(val, min_size=1, max_size=20).map(tuple),
    dwell_s=pos,
    repeat=st.booleans(),
)
sines = st.builds(
    Sine,
    offset=val,
    amplitude=val,
    freq_hz=st.floats(1e-3, 50.0),
    phase_rad=st.floats(-7.0, 7.0),
    duration_s=st.one_of(st.just(math.inf), pos),
)
ramps = st.builds(Ramp, start=val, end=val, duration_s=pos)


@st.composite
def tables(draw):
    n = draw(st.integers(1, 30))
    gaps = draw(st.lists(st.floats(1e-3, 10.0), min_size=n, max_size=n))
    t0 = draw(st.floats(0.0, 5.0))
    times = tuple(np.cumsum([t0, *gaps[1:]]).tolist())
    assume(all(b > a for a, b in itertools.pairwise(times)))
    return Table(times, tuple(draw(st.lists(val, min_size=n, max_size=n))))


anything = st.one_of(steps, sines, ramps, tables())


@given(traj=anything, t=tau)
def test_every_value_is_within_bounds_and_finite(traj, t):
    lo, hi = traj.bounds()
    v = traj.value(t)
    assert math.isfinite(v)
    assert lo - 1e-12 <= v <= hi + 1e-12


@given(traj=anything, t=tau)
def test_before_the_start_is_the_initial_value(traj, t):
    assume(not t > 0)  # negative, zero, nan, -inf
    assert traj.value(t) == traj.value(0.0)


@given(traj=anything, ts=st.lists(st.floats(-10.0, 1e4, allow_nan=False), min_size=1, max_size=50))
def test_vectorised_matches_scalar(traj, ts):
    arr = np.array([*ts, math.nan, math.inf, -math.inf])
    got = traj.values(arr)
    want = np.array([traj.value(float(x)) for x in arr])
    assert np.allclose(got, want, rtol=1e-12, atol=1e-15)


@given(s=steps, t=st.floats(0.0, 1e3))
def test_step_holds_levels_for_their_dwell(s, t):
    n = len(s.levels)
    k = math.floor(t / s.dwell_s)
    expected = s.levels[k % n] if s.repeat else s.levels[min(k, n - 1)]
    assert s.value(t) == expected
    if not s.repeat:
        assert s.value(n * s.dwell_s + t) == s.levels[-1]  # after the end: the last level
    assert s.value(0.0) == s.levels[0]


@given(s=steps, t=st.floats(0.0, 100.0), frac=st.floats(0.05, 0.95))
def test_repeating_step_is_periodic(s, t, frac):
    assume(s.repeat)
    x = (math.floor(t / s.dwell_s) + frac) * s.dwell_s  # well inside a dwell
    period = len(s.levels) * s.dwell_s
    assert s.value(x) == s.value(x + period)


@given(s=sines, t=st.floats(0.0, 1e3))
def test_sine_formula_and_hold(s, t):
    tt = min(t, s.duration_s)
    assert s.value(t) == pytest.approx(
        s.offset + s.amplitude * math.sin(2 * math.pi * s.freq_hz * tt + s.phase_rad), abs=1e-12
    )
    if math.isfinite(s.duration_s):
        assert s.value(s.duration_s + t) == s.value(s.duration_s)


@given(s=sines)
def test_sine_reaches_its_bounds(s):
    assume(math.isinf(s.duration_s) and abs(s.amplitude) > 1e-6)
    ts = np.linspace(0.0, 1.0 / s.freq_hz, 20001)
    v = s.values(ts)
    lo, hi = s.bounds()
    assert v.min() == pytest.approx(lo, abs=abs(s.amplitude) * 1e-6)
    assert v.max() == pytest.approx(hi, abs=abs(s.amplitude) * 1e-6)


@given(r=ramps, a=st.floats(0.0, 200.0), b=st.floats(0.0, 200.0))
def test_ramp_is_monotone_continuous_with_exact_ends(r, a, b):
    assert r.value(0.0) == r.start and r.value(r.duration_s) == r.end
    assert r.value(r.duration_s * 2 + a) == r.end
    lo, hi = min(a, b), max(a, b)
    slope = (r.end - r.start) / r.duration_s
    dv = r.value(hi) - r.value(lo)
    assert dv * slope >= -1e-15  # never moves against the ramp's direction
    assert abs(dv) <= abs(slope) * (hi - lo) + 1e-12  # Lipschitz: no jumps


@given(start=val, end=val, rate=st.floats(1e-4, 1.0))
def test_ramp_with_rate(start, end, rate):
    assume(abs(end - start) > 1e-6)
    r = Ramp.with_rate(start, end, rate)
    assert r.duration_s == pytest.approx(abs(end - start) / rate)
    assert r.value(r.duration_s / 2) == pytest.approx((start + end) / 2, abs=1e-12)


@given(tb=tables(), w=st.floats(0.0, 1.0))
def test_table_interpolates_through_its_samples(tb, w):
    for t, v in zip(tb.times, tb.points, strict=True):
        assert tb.value(t) == v
    assert tb.value(tb.times[-1] + 10.0) == tb.points[-1]
    for i in range(len(tb.times) - 1):
        t = tb.times[i] + w * (tb.times[i + 1] - tb.times[i])
        a, b = tb.points[i], tb.points[i + 1]
        assert min(a, b) - 1e-12 <= tb.value(t) <= max(a, b) + 1e-12


def test_csv_parsing():
    tb = Table.from_csv("# reference\ntime_s,strain\n0,0.01\n1.5; 0.02\n3\t0.015  # end\n")
    assert tb.times == (0.0, 1.5, 3.0) and tb.points == (0.01, 0.02, 0.015)
    with pytest.raises(TrajectoryError, match="line 3"):
        Table.from_csv("0,0.01\n1,0.02\n2,abc\n")
    with pytest.raises(TrajectoryError, match="increase strictly"):
        Table.from_csv("0,0.01\n1,0.02\n1,0.03\n")


def test_requests(tmp_path):
    assert parse_trajectory({"kind": "step", "levels": [0.01, 0.02], "dwell_s": 5}) == Step(
        (0.01, 0.02), 5.0
    )
    assert parse_trajectory(
        {"kind": "sine", "offset": 0.02, "amplitude": 0.01, "freq_hz": 0.05}
    ) == Sine(0.02, 0.01, 0.05)
    assert parse_trajectory({"kind": "ramp", "start": 0, "end": 0.03, "rate": 0.01}) == Ramp(
        0.0, 0.03, 3.0
    )
    csv = tmp_path / "ref.csv"
    csv.write_text("t,v\n0,0.01\n2,0.03\n")
    assert parse_trajectory({"kind": "file", "path": str(csv)}).value(1.0) == pytest.approx(0.02)
    assert parse_trajectory({"kind": "file", "samples": [[0, 0.01], [1, 0.02]]}).value(0.5) == (
        pytest.approx(0.015)
    )
    bad = [
        ({"kind": "spiral"}, "kind: must be one of step, sine, ramp, file"),
        ({"levels": [1]}, "kind: must be one of step, sine, ramp, file"),
        ({"kind": "step", "levels": [], "dwell_s": 1}, "levels:"),
        (
            {"kind": "step", "levels": [0.1], "dwell_s": 0},
            "dwell_s: Input should be greater than 0",
        ),
        ({"kind": "step", "levels": ["a"], "dwell_s": 1}, "levels: Input should be a valid number"),
        ({"kind": "sine", "offset": 0, "amplitude": 1, "freq_hz": 1, "extra": 1}, "extra:"),
        ({"kind": "ramp", "start": 0, "end": 1}, "give exactly one of duration_s and rate"),
        ({"kind": "file", "path": "rel.csv"}, "path must be absolute"),
        ({"kind": "file", "path": str(tmp_path / "nope.csv")}, "path: cannot read"),
        ({"kind": "file", "samples": [[1, 0.1], [0, 0.2]]}, "increase strictly"),
        ({"kind": "sine", "offset": 0, "amplitude": 1, "freq_hz": math.nan}, "freq_hz"),
    ]
    for spec, message in bad:
        with pytest.raises(TrajectoryError) as info:
            parse_trajectory(spec)
        assert message in str(info.value), (spec, str(info.value))


# -- issue 17: a `file` trajectory read by the daemon ---------------------------------------------

UNIFORM = "as a trajectory file (a readable regular file of at most"


def _refusal(path):
    with pytest.raises(TrajectoryError) as info:
        parse_trajectory({"kind": "file", "path": str(path)})
    return str(info.value)


def test_file_reads_are_bounded_and_never_block(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)  # nobody writes: a blocking open or read would hang for ever
    big = tmp_path / "big.csv"
    big.write_bytes(b"0,0.01\n" * (MAX_FILE_BYTES // 7 + 1))
    for path in ("/dev/zero", fifo, big, tmp_path):
        start = time.monotonic()
        reason = _refusal(path)
        assert time.monotonic() - start < 1.0
        assert reason == f"path: cannot read {path} {UNIFORM} {MAX_FILE_BYTES} bytes, UTF-8 CSV)"


def test_file_refusals_tell_nothing_about_the_file(tmp_path):
    secret = tmp_path / "secret.csv"
    secret.write_text("0,password_hunter2\n")
    secret.chmod(0o600)
    link = tmp_path / "link.csv"
    link.symlink_to("/dev/zero")
    assert "hunter2" not in _refusal(secret) and _refusal(secret) == "line 1: not a number"
    reasons = {_refusal(p).replace(str(p), "P") for p in (tmp_path / "nope.csv", link, tmp_path)}
    assert len(reasons) == 1, reasons  # missing, a device, a directory: one message
    bad_utf8 = tmp_path / "latin1.csv"
    bad_utf8.write_bytes(b"0,0.01\n1,\xe9\n")
    assert UNIFORM in _refusal(bad_utf8)
    order = tmp_path / "order.csv"
    order.write_text("0,0.01\n5,0.02\n3,0.0123456\n")
    assert "0.0123456" not in _refusal(order) and "row 2" in _refusal(order)


def test_step_dwell_is_bounded():
    with pytest.raises(TrajectoryError, match=r"dwell_s = 1e-300: must be a number of at least"):
        parse_trajectory({"kind": "step", "levels": [0.01, 0.02], "dwell_s": 1e-300})
    s = Step((0.01, 0.02, 0.03), MIN_DWELL_S, repeat=False)
    assert s.values(np.array([1e300, 0.0, 1.5e-3])).tolist() == [0.03, 0.01, 0.02]
    r = Step((0.01, 0.02), MIN_DWELL_S, repeat=True)
    assert set(r.values(np.array([1e300, 1e20]))) <= {0.01, 0.02}
