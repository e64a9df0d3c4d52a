"""The Rust LM MPC against the NumPy reference, and against a general bounded solver (scipy)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import least_squares

import smactl._core as core

import reference as ref
from fixtures import synthetic_tables

THERMAL = ref.Thermal()
#: Flexinol's latent heat (Dynalloy, 5.78 cal/g): the prediction's latent-heat path.
LATENT_J_PER_G = 24.18


def synthetic() -> tuple[list[float], list[list[float]], list[float], list[list[float]]]:
    """The synthetic SMA-like wire of the core's tests: 0.04 strain cold, 0 hot, a 20 K gap."""
    t = synthetic_tables()
    return t["foa_levels"], t["foa_weights"], t["fod_levels"], t["fod_weights"]


TABLES = synthetic()
NPM = ref._Npm(*TABLES)


def model(preset: str = "default", latent: bool = False, **overrides: object) -> core.Mpc:
    th = core.ThermalParams(latent_heat_j_per_g=LATENT_J_PER_G if latent else 0.0)
    return core.Mpc.with_model(*TABLES, preset=preset, settings=overrides or None, thermal=th)


def thermal(latent: bool) -> ref.Thermal:
    return ref.Thermal(latent_heat_j_per_g=LATENT_J_PER_G) if latent else THERMAL


def set_history(mpc: core.Mpc, hist: list[float]) -> ref._Mem:
    """Drives the core's memory and the reference's through the same temperatures."""
    mpc.reset(hist[0])
    mem = NPM.init(hist[0])
    NPM.step(mem, hist[0])
    for t in hist:
        y_core = mpc.observe(t)
        y_ref = NPM.step(mem, t)[0]
        assert abs(y_core - y_ref) <= 1e-12, (t, y_core, y_ref)
    return mem


def close(a: float, b: float, rel: float = 1e-9, abs_: float = 1e-12) -> bool:
    return abs(a - b) <= abs_ + rel * max(abs(a), abs(b))


settings_st = st.fixed_dictionaries(
    {
        "n1": st.integers(1, 3),
        "n2_extra": st.integers(0, 20),
        "nu": st.integers(1, 4),
        "block": st.integers(1, 6),
        "damping": st.sampled_from(["plain", "marquardt"]),
        "init": st.sampled_from(["hold", "feedforward", "best"]),
        "terminal_weight": st.sampled_from([0.0, 0.05, 0.2, 1.0]),
        "monotone": st.booleans(),
        "hold_band": st.sampled_from([0.0, 2e-4, 3e-3]),
        "units": st.sampled_from([(1.0, 1.0), (1e-3, 0.35)]),
        "lambda": st.floats(0.0, 0.2),
        "mu0": st.floats(1e-3, 100.0),
        "max_iter": st.integers(0, 10),
    }
)


def expand(d: dict[str, object]) -> dict[str, object]:
    out = dict(d)
    out["n2"] = int(out["n1"]) + int(out.pop("n2_extra"))  # type: ignore[call-overload]
    out["y_scale"], out["u_scale"] = out.pop("units")  # type: ignore[misc]
    return out


history_st = st.lists(st.floats(25.0, 135.0), min_size=1, max_size=10)


@given(hist=st.lists(st.floats(-30.0, 200.0), min_size=1, max_size=120))
def test_reference_npm_follows_the_core_memory(hist):
    mpc = model()
    mem = set_history(mpc, hist)
    snap = json.loads(mpc.memory_json())
    assert snap["base"] == mem.base
    assert [(e["t"], e["y"]) for e in snap["stack"]] == [(e.t, e.y) for e in mem.stack]
    assert (snap["peak"]["t"], snap["peak"]["y"]) == (mem.peak.t, mem.peak.y)


@given(
    s=settings_st,
    hist=history_st,
    t=st.floats(25.0, 135.0),
    u_prev=st.floats(0.0, 0.6),
    sp=st.lists(st.floats(-0.005, 0.045), min_size=1, max_size=25),
    bias=st.floats(-0.005, 0.005),
    u=st.lists(st.floats(0.1, 0.55), min_size=4, max_size=4),
    t_target=st.floats(30.0, 130.0),
    latent=st.booleans(),
)
def test_residuals_and_jacobian_match_reference(s, hist, t, u_prev, sp, bias, u, t_target, latent):
    settings = expand(s)
    mpc = model(latent=latent, **settings)
    mem = set_history(mpc, hist)
    uv = u[: settings["nu"]]
    e, jac = mpc.residuals(t, u_prev, 2.0, sp, uv, t_target, bias)
    given = ref.MpcProblem(NPM, thermal(latent), mpc.settings, t, mem, u_prev, 2.0, sp, bias)
    e_ref, jac_ref = ref.mpc_residuals(given, uv, t_target)
    assert len(e) == mpc.n_residuals == len(e_ref)
    scale = 1.0 + float(np.max(np.abs(e_ref)))
    assert np.allclose(e, e_ref, rtol=1e-9, atol=1e-12 * scale)
    jscale = 1.0 + float(np.max(np.abs(jac_ref)))
    assert np.allclose(jac, jac_ref, rtol=1e-9, atol=1e-11 * jscale)
    c = mpc.cost(t, u_prev, 2.0, sp, uv, t_target, bias)
    assert close(c, float(e_ref @ e_ref), rel=1e-9)


@given(
    hist=history_st,
    y=st.floats(-0.01, 0.05),
    r=st.floats(1.0, 3.0),
    band=st.sampled_from([0.0, 2e-4, 3e-3]),
    dt_hold=st.one_of(st.none(), st.floats(-3.0, 3.0)),
)
def test_feedforward_matches_reference(hist, y, r, band, dt_hold):
    mpc = model(hold_band=band)
    mem = set_history(mpc, hist)
    t = hist[-1]
    # The last target, a few kelvin from the present temperature, or none.
    t_hold = None if dt_hold is None else t + dt_hold
    t_star, u_ff = mpc.feedforward(t, y, r, t_hold=t_hold)
    hold = math.nan if t_hold is None else t_hold
    t_ref, u_ref = ref.mpc_feedforward(NPM, THERMAL, mpc.settings, mem, r, t, y, band, hold)
    # A moving preview ends at the same target, and the hold band does not apply to it.
    moving = mpc.feedforward(t, [y - 1e-3, y], r)
    assert moving == ref.mpc_feedforward(NPM, THERMAL, mpc.settings, mem, r, t, y, 0.0)
    assert close(t_star, t_ref, rel=1e-9) and close(u_ff, u_ref, rel=1e-9)
    assert 0.15 <= u_ff <= 0.5
    # The wire's way: heating when the target asks for less strain (this wire contracts when
    # heated), never past the present temperature the other way; the present one in the band.
    miss = NPM.step(mem.copy(), t)[0] - y
    cold, hot = (ref._steady_state(THERMAL, u, r) for u in (0.15, 0.5))
    here = min(max(t, cold), hot)
    if t_hold is not None and band > 0.0 and abs(NPM.step(mem.copy(), t_hold)[0] - y) <= band:
        assert t_star == t_hold
    elif abs(miss) <= band:
        assert t_star == t
    elif miss > 0.0:
        assert here <= t_star <= hot
    else:
        assert cold <= t_star <= here


def diverged_on_a_tie(a: list[dict[str, object]], b: list[dict[str, object]]) -> bool:
    """The two LM runs first differ at an accept/reject decision on costs equal to rounding
    (either outcome is correct there, and the runs legitimately part)."""
    for x, y in zip(a, b, strict=False):
        if x["accepted"] != y["accepted"]:
            c, tc = float(x["cost"]), float(x["trial_cost"])  # type: ignore[arg-type]
            return abs(tc - c) <= 1e-12 * abs(c)
    return False


def random_case(rng: np.random.Generator) -> dict[str, object]:
    return {
        "hist": list(rng.uniform(25.0, 135.0, size=int(rng.integers(1, 9)))),
        "u_prev": float(rng.uniform(0.15, 0.5)),
        "sp": float(rng.uniform(0.0, 0.04)),
        "bias": float(rng.uniform(-0.003, 0.003)),
    }


@pytest.mark.parametrize("preset", ["default", "thesis"])
def test_solve_matches_reference_on_random_cases(preset):
    rng = np.random.default_rng(20260)
    mpc = model(preset)
    s = mpc.settings
    ties = 0
    n = 300
    for _ in range(n):
        c = random_case(rng)
        mem = set_history(mpc, c["hist"])  # type: ignore[arg-type]
        t = c["hist"][-1]  # type: ignore[index]
        a = mpc.solve(t, c["u_prev"], 2.0, c["sp"], c["bias"], trace=True)
        b = ref.mpc_solve(
            ref.MpcProblem(NPM, THERMAL, s, t, mem, c["u_prev"], 2.0, [c["sp"]], c["bias"])
        )
        assert s["u_min"] <= a["u"] <= s["u_max"]
        if diverged_on_a_tie(a["trace"], b["trace"]):
            ties += 1
            continue
        assert abs(a["u"] - b["u"]) <= 1e-6, (c, a, b)
        assert np.allclose(a["u_vec"], b["u_vec"], atol=1e-6)
        assert close(a["cost"], b["cost"], rel=1e-6), (a["cost"], b["cost"])
        assert a["status"] == b["status"] and a["iterations"] == b["iterations"]
        for x, y in zip(a["trace"], b["trace"], strict=True):
            assert x["accepted"] == y["accepted"]
    assert ties <= n // 50, f"{ties} near-ties in {n} cases"


@given(
    s=settings_st,
    hist=history_st,
    t=st.floats(25.0, 135.0),
    u_prev=st.floats(0.0, 0.6),
    sp=st.floats(-0.005, 0.045),
    ramp=st.sampled_from([0.0, 1e-4]),
    bias=st.floats(-0.005, 0.005),
    latent=st.booleans(),
)
def test_solve_matches_reference_for_random_settings(s, hist, t, u_prev, sp, ramp, bias, latent):
    settings = expand(s)
    mpc = model(latent=latent, **settings)
    mem = set_history(mpc, hist)
    # A held setpoint (the hold band applies) or a moving preview (it does not).
    sps = [sp + ramp * j for j in range(int(settings["n2"]) + 1)]  # type: ignore[call-overload]
    a = mpc.solve(t, u_prev, 2.0, sps, bias, trace=True)
    b = ref.mpc_solve(
        ref.MpcProblem(NPM, thermal(latent), mpc.settings, t, mem, u_prev, 2.0, sps, bias)
    )
    assert 0.15 <= a["u"] <= 0.5 and all(0.15 <= v <= 0.5 for v in a["u_vec"])
    if not diverged_on_a_tie(a["trace"], b["trace"]):
        assert abs(a["u"] - b["u"]) <= 1e-6, (a, b)
        assert close(a["cost"], b["cost"], rel=1e-6)


def test_faults_are_a_status_with_u_min():
    mpc = model()
    mpc.reset(40.0)
    for args in [
        (math.nan, 0.2, 2.0, 0.02, 0.0),
        (40.0, math.inf, 2.0, 0.02, 0.0),
        (40.0, 0.2, 0.0, 0.02, 0.0),
        (40.0, 0.2, 2.0, math.nan, 0.0),
        (40.0, 0.2, 2.0, [], 0.0),
        (40.0, 0.2, 2.0, 0.02, math.nan),
    ]:
        sol = mpc.solve(*args)
        assert sol["status"] == "invalid_input" and sol["u"] == 0.15, args
        sps = args[3] if isinstance(args[3], list) else [args[3]]
        b = ref.mpc_solve(
            ref.MpcProblem(
                NPM, THERMAL, mpc.settings, args[0], NPM.init(40.0), *args[1:3], sps, args[4]
            )
        )
        assert b["status"] == "invalid_input" and b["u"] == 0.15
    sol = mpc.solve(40.0, 0.2, 1e300, 0.02)
    assert sol["status"] == "non_finite" and sol["u"] == 0.15
    assert math.isnan(mpc.observe(math.nan))
    # The feedforward alone: NaN, never an exception, for what the solve refuses.
    bad_ff = [
        (math.nan, 0.02, 2.0),
        (40.0, math.nan, 2.0),
        (40.0, [], 2.0),
        (40.0, 0.02, 0.0),
        (40.0, 0.02, math.nan),
        (40.0, 0.02, math.inf),
    ]
    for t, sp, r in bad_ff:
        assert all(math.isnan(v) for v in mpc.feedforward(t, sp, r)), (t, sp, r)
        if isinstance(sp, float):
            mem = NPM.init(40.0)
            got = ref.mpc_feedforward(NPM, THERMAL, mpc.settings, mem, r, t, sp)
            assert all(math.isnan(v) for v in got), (t, sp, r)


def test_settings_presets_and_errors():
    thesis = core.Mpc(preset="thesis").settings
    assert (thesis["n1"], thesis["n2"], thesis["nu"], thesis["lambda"]) == (2, 3, 2, 0.025)
    assert (thesis["mu0"], thesis["mu_factor"], thesis["max_iter"], thesis["ts"]) == (
        10.0,
        10.0,
        6,
        0.03,
    )
    assert (thesis["u_min"], thesis["u_max"], thesis["damping"]) == (0.15, 0.5, "plain")
    d = core.Mpc(settings={"n2": 20, "block": 10}).settings
    assert d["n2"] == 20 and d["block"] == 10 and d["terminal_weight"] == 0.2
    with pytest.raises(core.SmactlError, match="bogus"):
        core.Mpc(settings={"bogus": 1})
    with pytest.raises(core.SmactlError, match="nu"):
        core.Mpc(settings={"nu": 0})
    with pytest.raises(core.SmactlError, match="preset"):
        core.Mpc(preset="fast")
    with pytest.raises(core.SmactlError, match="no model"):
        core.Mpc().solve(40.0, 0.2, 2.0, 0.02)
    with pytest.raises(core.SmactlError, match="7 weights"):
        core.Mpc.with_model([1.0, 2.0], [[0.0] * 6, [0.0] * 7], [1.0, 2.0], [[0.0] * 7] * 2)
    mpc = model()
    with pytest.raises(core.SmactlError, match="reset"):
        mpc.memory_json()
    mpc.reset(30.0)
    for t in (90.0, 60.0, 80.0):
        mpc.observe(t)
    snap = mpc.memory_json()
    other = model()
    other.set_memory_json(snap)
    assert other.memory_json() == snap
    a = mpc.solve(80.0, 0.3, 2.0, [0.02, 0.021, 0.022], 0.001)
    b = other.solve(80.0, 0.3, 2.0, [0.02, 0.021, 0.022], 0.001)
    assert a == b
    assert mpc.solve(80.0, 0.3, 2.0, 0.02, memory=snap) == mpc.solve(80.0, 0.3, 2.0, 0.02)


def lm_start(mpc: core.Mpc, sol: dict[str, object], u_prev: float) -> np.ndarray:
    s = mpc.settings
    hold = min(max(u_prev, s["u_min"]), s["u_max"])
    guess = sol["u_ff"] if s["init"] == "feedforward" else hold
    return np.full(s["nu"], guess)


def test_lm_reaches_the_bounded_least_squares_optimum():
    """Default settings vs scipy's bounded trust-region least squares on the same cost.

    From the LM's own first guess (a local comparison) the LM is within 1e-3 of scipy's cost on
    every case; against the best of four scipy starts (a global one) it is within 1 % on at
    least 98 % of the cases: the remaining ones sit behind a jump of the cost where the NPM's
    minor loop is wiped out (measured: 1 in 400, docs/mpc.md).
    """
    rng = np.random.default_rng(7)
    mpc = model()
    s = mpc.settings
    lo, hi = s["u_min"], s["u_max"]
    n, local_worst, global_misses = 150, 0.0, 0
    for _ in range(n):
        c = random_case(rng)
        mem = set_history(mpc, c["hist"])  # type: ignore[arg-type]
        t = c["hist"][-1]  # type: ignore[index]
        sol = mpc.solve(t, c["u_prev"], 2.0, c["sp"], c["bias"])
        t_term = sol["t_target"]
        given = ref.MpcProblem(NPM, THERMAL, s, t, mem, c["u_prev"], 2.0, [c["sp"]], c["bias"])

        def fun(u: np.ndarray, given: ref.MpcProblem = given, t_term: float = t_term) -> np.ndarray:
            return ref.mpc_residuals(given, u, t_term)[0]

        def jac(u: np.ndarray, given: ref.MpcProblem = given, t_term: float = t_term) -> np.ndarray:
            return ref.mpc_residuals(given, u, t_term)[1]

        def solve_from(x0: np.ndarray, fun=fun, jac=jac) -> float:
            x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
            r = least_squares(fun, x0, jac=jac, bounds=(lo, hi), xtol=1e-12, ftol=1e-12)
            return float(r.fun @ r.fun)

        local = solve_from(lm_start(mpc, sol, c["u_prev"]))
        best = min(local, *(solve_from(np.full(s["nu"], v)) for v in (lo, hi, 0.5 * (lo + hi))))
        local_worst = max(local_worst, (sol["cost"] - local) / max(local, 1e-12))
        if sol["cost"] > 1.01 * best + 1e-9:
            global_misses += 1
    assert local_worst <= 1e-3, local_worst
    assert global_misses <= n // 50, global_misses


#: The input kinds beside the current (its cases are the tests above), each with its supply.
OTHER_INPUTS = [("voltage", 0.0), ("pwm", 12.0), ("pwm", 25.0), ("power", 0.0)]


def in_kind(th: ref.Thermal, amps: float, r: float = 2.0) -> float:
    """The input of `th`'s kind that delivers what `amps` A delivers into `r`."""
    return th.input_for_power(amps * amps * r, r)


def kind_model(kind: str, supply: float, latent: bool, **settings: object) -> core.Mpc:
    """The synthetic model driven by `kind`, its limits the thesis's 0.15-0.5 A carried over."""
    th = ref.Thermal(input=kind, supply_v=supply)
    core_th = core.ThermalParams(
        input=kind, supply_v=supply, latent_heat_j_per_g=LATENT_J_PER_G if latent else 0.0
    )
    limits = {"u_min": in_kind(th, 0.15), "u_max": in_kind(th, 0.5)}
    return core.Mpc.with_model(*TABLES, settings={**settings, **limits}, thermal=core_th)


@pytest.mark.parametrize(("kind", "supply"), OTHER_INPUTS)
@given(
    s=settings_st,
    hist=history_st,
    t=st.floats(25.0, 135.0),
    amps=st.lists(st.floats(0.1, 0.55), min_size=5, max_size=5),
    sp=st.lists(st.floats(-0.005, 0.045), min_size=1, max_size=25),
    bias=st.floats(-0.005, 0.005),
    latent=st.booleans(),
)
def test_every_input_kind_residuals_jacobian_and_solve_match_reference(
    kind, supply, s, hist, t, amps, sp, bias, latent
):
    """The MPC's residuals, Jacobian (through dP/du) and LM solve for a voltage, PWM or power
    input against the reference's, on random cases in the input's own unit."""
    settings = expand(s)
    mpc = kind_model(kind, supply, latent, **settings)
    th = ref.Thermal(
        input=kind, supply_v=supply, latent_heat_j_per_g=LATENT_J_PER_G if latent else 0.0
    )
    mem = set_history(mpc, hist)
    u_prev, *rest = (in_kind(th, a) for a in amps)
    uv = rest[: settings["nu"]]  # type: ignore[misc]
    e, jac = mpc.residuals(t, u_prev, 2.0, sp, uv, 80.0, bias)
    given_ = ref.MpcProblem(NPM, th, mpc.settings, t, mem, u_prev, 2.0, sp, bias)
    e_ref, jac_ref = ref.mpc_residuals(given_, np.asarray(uv), 80.0)
    scale = 1.0 + float(np.max(np.abs(e_ref)))
    assert np.allclose(e, e_ref, rtol=1e-9, atol=1e-12 * scale)
    jscale = 1.0 + float(np.max(np.abs(jac_ref)))
    assert np.allclose(jac, jac_ref, rtol=1e-9, atol=1e-11 * jscale)
    a = mpc.solve(t, u_prev, 2.0, sp, bias, trace=True)
    b = ref.mpc_solve(given_)
    lo, hi = mpc.settings["u_min"], mpc.settings["u_max"]
    assert lo <= a["u"] <= hi
    if not diverged_on_a_tie(a["trace"], b["trace"]):
        assert abs(a["u"] - b["u"]) <= 1e-6 * (hi - lo) / 0.35, (a, b)
        assert close(a["cost"], b["cost"], rel=1e-6)
