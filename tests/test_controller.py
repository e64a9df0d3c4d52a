"""The whole control step through the binding: closed loop on the simulated wire, batch step,
snapshot/restore, settings errors, and safety on bad input."""

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import smactl
from smactl import _core

from fixtures import synthetic_tables


def model_json() -> str:
    tab = synthetic_tables()

    def curves(levels, weights):
        return [
            {"level_c": lv, "weights": w, "rms": 0.0, "samples": 1}
            for lv, w in zip(levels, weights, strict=True)
        ]

    return json.dumps(
        {
            "format": "smactl-model",
            "version": 1,
            "thermal": json.loads(smactl.ThermalParams.thesis().to_json()),
            "foa": {"curves": curves(tab["foa_levels"], tab["foa_weights"])},
            "fod": {"curves": curves(tab["fod_levels"], tab["fod_weights"])},
        }
    )


def closed_loop(ctrl, plant, setpoints, per):
    u, out = 0.0, []
    for sp in setpoints:
        for _ in range(per):
            s = plant.step(u, 0.03)
            o = ctrl.step(
                s["strain"],
                sp,
                s["voltage_v"] / max(s["current_a"], 1e-3) if s["current_a"] > 1e-3 else math.nan,
            )
            u = o["command_a"]
            out.append((s["strain_true"], sp, o))
    return out


def test_tracks_the_simulated_wire_both_ways_and_snapshot_continues():
    # The synthetic model is not the plant: only bounded behaviour and determinism are held
    # here; tracking figures on the identified model are the demo's (see docs/mpc.md).
    a = _core.Controller(model_json())
    plant = _core.Plant(seed=2)
    trace = closed_loop(a, plant, [0.03, 0.015], 400)
    assert all(o["fault"] == "none" for *_, o in trace)
    assert all(0.15 <= o["command_a"] <= 0.5 for *_, o in trace)
    snap, plant_snap = a.snapshot(), plant.snapshot()
    b = _core.Controller(model_json())
    b.restore(snap)
    p2 = _core.Plant.from_snapshot(plant_snap)
    ra = closed_loop(a, plant, [0.02], 200)
    rb = closed_loop(b, p2, [0.02], 200)
    assert [o["command_a"] for *_, o in ra] == [o["command_a"] for *_, o in rb]


def test_bank_equals_single_controllers():
    n = 3
    bank = _core.ControllerBank([model_json()] * n)
    singles = [_core.Controller(model_json()) for _ in range(n)]
    rng = np.random.default_rng(0)
    # A camera's latency on the second half (one actuator's unknown): per actuator as alone.
    latency = np.array([0.06, np.nan, 0.045])
    for k in range(200):
        strain = rng.uniform(0.0, 0.045, n)
        sp = rng.uniform(0.01, 0.04, n)
        lat = latency if k >= 100 else None
        out = bank.step(strain, sp, np.full(n, 2.0), np.ones(n, bool), np.zeros(n), None, lat)
        for i, c in enumerate(singles):
            li = float(latency[i]) if k >= 100 else math.nan
            o = c.step(float(strain[i]), float(sp[i]), 2.0, latency_s=li)
            assert out["command_a"][i] == o["command_a"]
            assert np.array_equal(out["ekf_innovation"][i], o["ekf_innovation"], equal_nan=True)
            assert out["fault"][i] == o["fault"]
    with pytest.raises(smactl.SmactlError, match="length 3"):
        bank.step(np.zeros(2), np.zeros(3), np.zeros(3), np.ones(3, bool), np.zeros(3))
    with pytest.raises(smactl.SmactlError, match="length 3"):
        bank.step(*(np.zeros(3),) * 3, np.ones(3, bool), np.zeros(3), None, np.zeros(2))
    with pytest.raises(smactl.SmactlError, match="out of range"):
        bank.set_mode(5, "pid")


def test_settings_errors_name_the_key():
    with pytest.raises(smactl.SmactlError, match=r"controller\.mpc.*n22"):
        _core.Controller(model_json(), json.dumps({"mpc": {"n22": 3}}))
    with pytest.raises(smactl.SmactlError, match="u_min_a"):
        _core.Controller(model_json(), json.dumps({"u_min_a": 0.9}))
    with pytest.raises(smactl.SmactlError, match="preset"):
        _core.Controller(model_json(), preset="fast")
    with pytest.raises(smactl.SmactlError, match="mode"):
        _core.Controller(model_json()).mode = "bang-bang"
    thesis = json.loads(_core.controller_settings("thesis"))
    assert thesis["mpc"]["n2"] == 3 and thesis["ekf"]["q"] == 0.1


values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1, 1))


@given(
    st.lists(st.tuples(values, values, values, st.booleans(), values), min_size=1, max_size=40),
    st.sampled_from(["mpc", "pid", "open-loop"]),
)
def test_no_input_crashes_and_the_current_stays_safe(xs, mode):
    c = _core.Controller(model_json())
    c.mode = mode
    for strain, sp, r, valid, ol in xs:
        o = c.step(strain, sp, r, valid, ol)
        assert o["command_a"] == 0.0 or 0.0 <= o["command_a"] <= 0.5
        if o["fault"] != "none":
            assert o["command_a"] == 0.0
        assert math.isfinite(c.temperature_c)
