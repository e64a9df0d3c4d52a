"""Rust ANPM (iterated EKF, (2.23)-(2.33)) against the NumPy reference, and its guards."""

import json
import math

import numpy as np
import pytest
from hypothesis import assume, event, example, given
from hypothesis import strategies as st

import smactl
from smactl import _core

import reference as ref

Tables = tuple[list[float], list[list[float]], list[float], list[list[float]]]


def sma_tables(n: int = 13) -> Tables:
    """An SMA-like model (strain 0.04 cold to 0 hot; heating near 85 C, cooling near 65 C)."""
    levels = [30.0 + 8.0 * i for i in range(n)]
    foa, fod = [], []
    for lv in levels:
        start = 0.04 * (1.0 - float(ref.logsig(0.25 * (lv - 65.0))))
        foa.append([0.3, 0.2, -0.3 * 85.0, -0.2 * 90.0, -start * 0.7, -start * 0.3, start])
        gap = 0.04 * float(ref.logsig(0.25 * (lv - 85.0)))
        fod.append([-0.3, -0.2, 0.3 * 65.0, 0.2 * 60.0, gap * 0.7, gap * 0.3, 0.04 - gap])
    return levels, foa, levels, fod


@st.composite
def random_tables(draw: st.DrawFn) -> Tables:
    """Random sigmoid-shaped tables of 2 to 6 curves over random increasing levels."""

    def table() -> tuple[list[float], list[list[float]]]:
        n = draw(st.integers(2, 6))
        lo = draw(st.floats(20.0, 60.0))
        gaps = draw(st.lists(st.floats(2.0, 20.0), min_size=n - 1, max_size=n - 1))
        levels = list(np.cumsum([lo, *gaps]))
        ws = []
        for _ in range(n):
            iw = [draw(st.floats(0.05, 0.5)) * draw(st.sampled_from([-1, 1])) for _ in range(2)]
            # Two distinct neurons: identical ones make the pair exactly degenerate.
            c0 = draw(st.floats(40.0, 90.0))
            centre = [c0, c0 + draw(st.floats(10.0, 40.0))]
            # Output weights away from 0: a zero one makes its input weights unobservable.
            lw = [draw(st.floats(0.002, 0.03)) * draw(st.sampled_from([-1, 1])) for _ in range(2)]
            b = draw(st.floats(0.0, 0.04))
            ws.append([iw[0], iw[1], -iw[0] * centre[0], -iw[1] * centre[1], lw[0], lw[1], b])
        # Two identical curves make the pair's gradients collinear: P's update is then rank
        # deficient and cancels far below 1e-8 (a shrunk hypothesis example found it).
        assume(len({tuple(w) for w in ws}) == len(ws))
        # Likewise a neuron shared by two curves (hypothesis shrinks towards one): no two
        # hidden units of a table may have the same input weight and bias.
        units = [(w[0], w[2]) for w in ws] + [(w[1], w[3]) for w in ws]
        assume(len(set(units)) == len(units))
        return [float(x) for x in levels], ws

    foa_l, foa_w = table()
    fod_l, fod_w = table()
    return foa_l, foa_w, fod_l, fod_w


def settings_for(kind: str, iterations: int) -> dict:
    s = _core.ekf_settings("thesis" if kind == "thesis" else "default")
    s["iterations"] = iterations
    if kind == "pull":
        s["pull"] = 1e-3
    if kind == "identity":
        s.update(scaling="identity", p0=1e-6, p_max=1e-5, max_weight_step=1.0)
    if kind == "tight":
        # Guards near the typical step, so both sides of each decision are compared.
        s.update(max_curve_dev=3e-4, max_weight_step=3e-3, max_post_ratio=1.0, post_slack=0.0)
    if kind == "direction":
        # The controller's default: no update may turn a branch further against the wire.
        s.update(max_wrong_way=0.0)
    return s


def assert_close(a: object, b: object, rel: float = 1e-9) -> None:
    """Normwise relative closeness: every entry within rel of the array's largest entry."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(float(np.max(np.abs(b))), 1e-300)
    assert np.all(np.abs(a - b) <= rel * scale), float(np.max(np.abs(a - b)) / scale)


#: The covariance update P - K H'P cancels when a measurement is informative, and more when
#: the pair's gradients are nearly collinear (hypothesis shrinks towards curves that share
#: neurons: 1.5e-8 and 1.9e-8 seen) or tiny (a sample 80 K beyond the last curve level, where
#: every log-sigmoid saturates: 1.1e-7 seen), so P and its trace are held to 1e-6 normwise;
#: weights and innovations stay at 1e-9.
P_REL = 1e-6
#: Absolute tolerance on strains after an update, strain (1e-10 is 0.01 nm on a 10 cm wire):
#: at the saturated sample above the two sides' outputs differed by 5e-12 and 2e-11, rounding
#: through three iterations, far below anything a formula error would give.
Y_ABS = 1e-10


def assert_same_state(anpm: _core.Anpm, r: ref.AnpmReference, rel: float = 1e-9) -> None:
    tabs = anpm.tables()
    assert_close(tabs["foa_weights"], r.tables["heating"][1], rel)
    assert_close(tabs["fod_weights"], r.tables["cooling"][1], rel)
    rel = max(rel, P_REL)
    assert_close(anpm.covariance(), r.p, rel)
    key = anpm.active_pair()
    assert key == r.key
    for b in ("heating", "cooling"):
        for i in range(len(r.cov[b])):
            assert_close(anpm.curve_covariance(b, i), r._block(b, i), rel)


def guard_tie(got: dict, want: dict, s: dict) -> bool:
    """Whether the core and the reference decided one update differently only at a guard's
    exact limit, where rounding may go either way (from there on the filters legitimately
    differ)."""
    # The post-fit guard: `tight` puts it at ratio 1, slack 0, so an update that changes
    # nothing leaves post == before up to rounding.
    lim = s["max_post_ratio"] * abs(want.get("residual_before", math.nan)) + s["post_slack"]
    tie = "post_fit_worse" in (got["reason"], want["reason"]) and math.isclose(
        abs(want.get("innovation_post", math.nan)), lim, rel_tol=1e-9, abs_tol=1e-15
    )
    # The wrong-way guard: the prediction after the update lands on the anchor (`after` = 0
    # against `max_wrong_way` = 0) up to rounding.
    return tie or (
        "wrong_way" in (got["reason"], want["reason"])
        and s.get("max_wrong_way") is not None
        and math.isclose(
            want.get("wrong_way_after", math.nan), s["max_wrong_way"], rel_tol=1e-9, abs_tol=1e-15
        )
    )


history = st.lists(st.floats(20.0, 130.0), min_size=0, max_size=25)


@given(
    tables=random_tables(),
    hist=history,
    t=st.floats(20.0, 130.0),
    dy=st.floats(-5e-3, 5e-3),
    kind=st.sampled_from(["default", "thesis", "pull", "identity", "tight", "direction"]),
    iterations=st.integers(1, 3),
)
def test_one_update_matches_reference(tables, hist, t, dy, kind, iterations):
    s = settings_for(kind, iterations)
    anpm = _core.Anpm(*tables, settings=s)
    r = ref.AnpmReference(*tables, settings=s)
    # The history only moves the memory: NaN measurements are skipped by both.
    for x in hist:
        assert anpm.step(x, math.nan)["status"] == "skipped"
        r.step(x, math.nan)
    y = anpm.predict(t) + dy
    got = anpm.step(t, y)
    want = r.step(t, y)
    if (got["status"], got["reason"]) != (want["status"], want["reason"]):
        assert guard_tie(got, want, s), (got, want)
        event("post-fit guard tie")
        return
    event(f"{kind}: {got['status']} {got['reason'] or ''}")
    assert math.isclose(got["y_pred"], want["y_step"], rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(got["innovation"], want["innovation"], rel_tol=1e-9, abs_tol=1e-12)
    if got["status"] == "updated":
        post, want_post = got["innovation_post"], want["innovation_post"]
        assert math.isclose(post, want_post, rel_tol=1e-7, abs_tol=Y_ABS)
        assert math.isclose(got["p_trace"], want["p_trace"], rel_tol=P_REL)
    assert_same_state(anpm, r)
    # The refreshed running extremum: the next prediction agrees too.
    assert math.isclose(anpm.predict(t + 0.5), r.mem.step(t + 0.5), rel_tol=1e-9, abs_tol=Y_ABS)


@given(
    tables=random_tables(),
    temps=st.lists(st.floats(20.0, 130.0), min_size=5, max_size=40),
    kind=st.sampled_from(["default", "thesis", "tight", "direction"]),
    seed=st.integers(0, 2**32 - 1),
)
@example(
    tables=(
        [22.0, 24.0, 26.0, 29.0],
        [
            [-0.375, -0.4375, 15.0, 21.875, -0.015625, -0.0234375, 0.03125],
            [-0.125, -0.125, 5.0, 6.25, -0.015625, -0.015625, 0.0],
            [-0.5, -0.25, 20.0, 12.5, -0.015625, -0.015625, 0.0],
            [-0.25, -0.5, 10.0, 25.0, -0.015625, -0.015625, 0.0],
        ],
        [26.0, 28.0, 30.0, 32.0, 49.0],
        [
            [-0.4375, -0.1875, 17.5, 9.375, -0.015625, -0.015625, 0.0],
            [-0.375, -0.125, 15.0, 6.25, -0.015625, -0.015625, 0.0],
            [-0.25, -0.25, 10.0, 12.5, -0.015625, -0.015625, 0.0],
            [-0.5, -0.5, 20.0, 25.0, -0.015625, -0.015625, 0.0],
            [
                -0.421875,
                -0.3269792367999389,
                16.875,
                16.813885442321858,
                -0.015625,
                -0.008,
                0.006913736281727544,
            ],
        ],
    ),
    temps=[
        20.0,
        20.0,
        125.0,
        20.0,
        21.0,
        20.0,
        20.0,
        20.0,
        20.0,
        20.0,
        21.0,
        20.0,
        20.0,
        114.75,
        113.875,
    ],
    kind="tight",
    seed=1,
).via("discovered failure")
@example(
    tables=(
        [20.0, 22.0, 24.0],
        [
            [-0.375, -0.375, 15.0, 18.75, -0.015625, -0.015625, 0.0],
            [-0.25, -0.25, 10.0, 12.5, -0.015625, -0.015625, 0.0],
            [-0.5, -0.5, 20.0, 25.0, -0.015625, -0.015625, 0.0],
        ],
        [57.0, 64.5],
        [
            [-0.5, -0.5, 20.0, 25.0, -0.015625, -0.015625, 0.0],
            [-0.109375, 0.25, 9.734375, -27.25, -0.0078125, 0.005170215801915122, 0.0],
        ],
    ),
    temps=[104.0, 21.0, 95.0, 38.0, 39.0, 20.0, 21.0, 20.0],
    kind="default",
    seed=98107,
).via("discovered failure")
def test_many_updates_match_reference(tables, temps, kind, seed):
    s = settings_for(kind, 2)
    anpm = _core.Anpm(*tables, settings=s, t0=temps[0])
    r = ref.AnpmReference(*tables, settings=s)
    r.mem.init(temps[0])
    rng = np.random.default_rng(seed)
    for t in temps:
        y = anpm.predict(t) + float(rng.normal(0.0, 2e-3))
        got, want = anpm.step(t, y), r.step(t, y)
        if (got["status"], got["reason"]) != (want["status"], want["reason"]):
            assert guard_tie(got, want, s), (got, want)
            event("post-fit guard tie")
            return
        assert got["diverged"] == want["diverged"]
    # Rounding grows with the updates, most where samples lie far beyond the curve levels (1.2e-7
    # normwise on the weights seen, 80 K past the last level): 1e-6, as P; a formula error
    # shows at 1e-3 and above.
    assert_same_state(anpm, r, rel=1e-6)


def test_adaptation_beats_the_offline_model():
    """A true wire 3 C hotter with 10 % more strain: the ANPM's one-step-ahead error falls far
    below the offline NPM's (the open-loop NPM is the ANPM with every update skipped)."""
    levels, foa, _, fod = sma_tables()

    def shifted(ws: list[list[float]]) -> list[list[float]]:
        return [
            [w[0], w[1], w[2] - 3 * w[0], w[3] - 3 * w[1], *(np.array(w[4:6]) * 1.1), w[6]]
            for w in ws
        ]

    rng = np.random.default_rng(1)
    temps, t = [], 60.0
    for target in rng.uniform(30.0, 126.0, size=12):
        steps = max(1, int(abs(target - t) / 0.1))
        temps.extend(np.linspace(t, target, steps + 1)[1:])
        t = target
    n = len(temps)
    truth = _core.Anpm(levels, shifted(foa), levels, shifted(fod), t0=temps[0])
    y_true = np.array(truth.run(temps, [math.nan] * n)["y_pred"])
    y_meas = y_true + rng.normal(0.0, 4e-4, size=n)
    offline = _core.Anpm(levels, foa, levels, fod, t0=temps[0])
    y_off = np.array(offline.run(temps, [math.nan] * n)["y_pred"])
    for preset in ("default", "thesis"):
        anpm = _core.Anpm(
            levels, foa, levels, fod, settings=_core.ekf_settings(preset), t0=temps[0]
        )
        out = anpm.run(temps, list(y_meas))
        e = np.array(out["y_pred"]) - y_true
        rms, rms_off = float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean((y_off - y_true) ** 2)))
        assert rms < 0.2 * rms_off, (preset, rms, rms_off)
        assert out["status"].count("updated") > 0.95 * n
        assert not anpm.diverged


def test_guards_from_python():
    levels, foa, _, fod = sma_tables()
    anpm = _core.Anpm(levels, foa, levels, fod, t0=40.0)
    for t in (45.0, 50.0, 55.0):
        assert anpm.step(t, anpm.predict(t) + 1e-3)["status"] == "updated"
    before = (anpm.tables(), anpm.covariance(), anpm.active_pair())
    for t, y in [(60.0, math.nan), (math.nan, 0.01), (math.inf, 0.01), (60.0, -math.inf)]:
        out = anpm.step(t, y)
        assert out["status"] == "skipped" and out["reason"].startswith("non_finite")
    for y in (1e300, -1e300, 1.0):
        out = anpm.step(60.0, y)
        assert (out["status"], out["reason"]) == ("rejected", "innovation_too_large")
    assert before == (anpm.tables(), anpm.covariance(), anpm.active_pair())
    h = anpm.health()
    assert (h["updated"], h["skipped"], h["rejected"]) == (3, 4, 3)
    with pytest.raises(smactl.SmactlError, match="same length"):
        anpm.run([1.0, 2.0], [0.0])
    with pytest.raises(smactl.SmactlError, match="unknown field"):
        _core.Anpm(levels, foa, levels, fod, settings={"qq": 1.0})
    with pytest.raises(smactl.SmactlError, match=r"ekf\.q must be finite"):
        _core.Anpm(levels, foa, levels, fod, settings={"q": math.nan})
    with pytest.raises(smactl.SmactlError, match=r"ekf\.r"):
        _core.Anpm(levels, foa, levels, fod, settings={"r": -1.0})
    with pytest.raises(smactl.SmactlError, match="7 weights"):
        _core.Anpm(levels, [[1.0]] * 13, levels, fod)
    with pytest.raises(smactl.SmactlError, match="preset"):
        _core.ekf_settings("fast")
    with pytest.raises(smactl.SmactlError, match="branch"):
        anpm.curve_covariance("sideways", 0)


@given(seq=st.lists(st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)), max_size=30))
def test_any_input_never_stores_a_non_finite_value(seq):
    levels, foa, _, fod = sma_tables()
    anpm = _core.Anpm(levels, foa, levels, fod, settings=_core.ekf_settings("thesis"))
    for t, y in seq:
        out = anpm.step(t, y)
        assert out["status"] in ("updated", "skipped", "rejected")
        tabs = anpm.tables()
        assert np.all(np.isfinite(tabs["foa_weights"])) and np.all(np.isfinite(tabs["fod_weights"]))
        assert np.all(np.isfinite(anpm.covariance()))


def test_snapshot_restore_and_reset_to_offline():
    levels, foa, _, fod = sma_tables()
    a = _core.Anpm(levels, foa, levels, fod, t0=30.0)
    temps = [30.0 + 40.0 * (1 - math.cos(0.01 * k)) for k in range(600)]
    ys = [0.5 * a.predict(t) + 0.01 for t in temps]
    a.run(temps[:300], ys[:300])
    text = a.snapshot()
    b = _core.Anpm(levels, foa, levels, fod)
    b.restore(text)
    assert json.loads(b.snapshot()) == json.loads(text)
    ra, rb = a.run(temps[300:], ys[300:]), b.run(temps[300:], ys[300:])
    assert ra == rb
    assert a.snapshot() == b.snapshot()
    with pytest.raises(smactl.SmactlError, match="snapshot"):
        b.restore('{"not": "a snapshot"}')
    assert a.snapshot() == b.snapshot()
    assert a.tables() != a.offline_tables()
    a.reset_to_offline()
    assert a.tables() == a.offline_tables()
    assert a.active_pair() is None and not a.diverged
    assert a.health()["resets"] == 1
