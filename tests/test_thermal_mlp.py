"""Rust thermal model and FOR-curve network against the NumPy reference (1e-9 relative)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import smactl

import reference as ref

finite = st.floats(-3.0, 3.0, allow_nan=False)
weights = st.lists(finite, min_size=7, max_size=7)


def close(a: float, b: float, rel: float = 1e-9) -> bool:
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


@given(w=weights, t=st.floats(-40.0, 200.0))
def test_mlp_matches_reference(w, t):
    y, dy_dt, dy_dw = smactl.mlp_eval(w, t)
    assert close(y, float(ref.mlp_value(w, t)))
    assert close(dy_dt, float(ref.mlp_slope(w, t)))
    assert np.allclose(dy_dw, ref.mlp_grad(w, t), rtol=1e-9, atol=1e-12)
    assert y == smactl.mlp_value(w, t)


@given(
    t=st.floats(-20.0, 200.0), u=st.floats(0.0, 0.8), r=st.floats(0.5, 5.0), ts=st.floats(1e-4, 0.1)
)
def test_thermal_step_matches_reference(t, u, r, ts):
    p = smactl.ThermalParams.thesis()
    assert close(p.step(t, u, r, ts), ref.Thermal().step(t, u, r, ts))
    assert close(p.derivative(t, u, r), ref.Thermal().derivative(t, u, r))


#: Every input kind, with a supply for pwm drawn by the strategy.
drives = st.one_of(
    st.sampled_from([("current", 0.0), ("voltage", 0.0), ("power", 0.0)]),
    st.tuples(st.just("pwm"), st.floats(3.0, 48.0)),
)


@given(
    drive=drives,
    t=st.floats(-20.0, 200.0),
    p=st.floats(0.0, 3.0),
    r=st.floats(0.5, 12.0),
    ts=st.floats(1e-4, 0.1),
)
def test_every_input_kind_matches_reference(drive, t, p, r, ts):
    """The power each input delivers, the step, its partials and the steady state, for every
    kind, against the reference; the input drawn as the one delivering `p` W into `r`."""
    kind, supply = drive
    core = smactl.ThermalParams(input=kind, supply_v=supply)
    th = ref.Thermal(input=kind, supply_v=supply)
    assert (core.input, core.supply_v) == (kind, supply)
    assert core.input_unit == {"current": "A", "voltage": "V", "pwm": "duty", "power": "W"}[kind]
    u = th.input_for_power(p, r)
    assert close(core.input_for_power(p, r), u)
    assert close(core.power(u, r), th.power(u, r)) and close(th.power(u, r), p)
    assert close(core.dpower_du(u, r), th.dpower_du(u, r))
    assert close(core.equivalent_current(u, r) ** 2 * r, p)
    assert close(core.step(t, u, r, ts), th.step(t, u, r, ts))
    assert close(core.derivative(t, u, r), th.derivative(t, u, r))
    got, want = core.step_partials(t, u, r, ts), ref._step_partials(th, t, u, r, ts)
    assert all(close(a, b) for a, b in zip(got, want, strict=True)), (got, want)
    assert close(core.steady_state(u, r), ref._steady_state(th, u, r))
    t_hot = 21.0 + 100.0 * p / 3.0
    assert close(core.steady_current(t_hot, r), ref._steady_current(th, t_hot, r))


def test_input_kinds_roundtrip_and_refuse_nonsense():
    pwm = smactl.ThermalParams(input="pwm", supply_v=24.0)
    assert smactl.ThermalParams.from_json(pwm.to_json()) == pwm
    assert '"input":{"kind":"pwm","supply_v":24.0,"unit":"duty"}' in pwm.to_json()
    assert "input" not in smactl.ThermalParams().to_json()  # the current input: as before
    assert smactl.ThermalParams().with_input("pwm", 24.0) == pwm
    for kw, says in [
        ({"input": "amps"}, "input must be one of current, voltage, pwm, power"),
        ({"input": "pwm"}, "supply_v"),
        ({"input": "pwm", "supply_v": math.nan}, "supply_v"),
    ]:
        with pytest.raises(smactl.SmactlError, match=says):
            smactl.ThermalParams(**kw)  # type: ignore[arg-type]


def test_mlp_rejects_wrong_length_and_is_safe_on_nonfinite():
    with pytest.raises(smactl.SmactlError, match="7 weights"):
        smactl.mlp_value([1.0, 2.0], 3.0)
    assert math.isnan(smactl.mlp_value([1.0] * 7, math.nan))
    assert math.isfinite(smactl.mlp_value([1.0] * 7, math.inf))


def test_thermal_params_validate_and_roundtrip():
    with pytest.raises(smactl.SmactlError, match="mass_g"):
        smactl.ThermalParams(mass_g=-1.0)
    p = smactl.ThermalParams(h0=60.0)
    assert smactl.ThermalParams.from_json(p.to_json()) == p
    with pytest.raises(smactl.SmactlError, match="unknown field"):
        smactl.ThermalParams.from_json('{"mass_g": 1, "bogus": 2}')
