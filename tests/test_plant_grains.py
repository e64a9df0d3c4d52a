"""The grains plant family (docs/plant.md, "The grains family"): its presets through the same
Plant API, disturbances, snapshots and sim backend as the Preisach family; its major loop, its
minor loops that the load moves (not congruent), its rate limit; `smactl sim` and
identification on it; and the Preisach family's outputs bit for bit as before the family."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl._core import Plant, SmactlError
from smactl.cli import main
from smactl.config.models import builtin_model_path
from smactl.daq.sim import PlantConfig, SimBackend, load_plant
from smactl.model.identify import (
    IdentifySettings,
    current_range,
    identify_simulated,
    thermal_for_plant,
)
from smactl.runlog import RunData

GRAINS = ("grains_90c", "grains_90c_wide", "grains_70c")
PREISACH = ("flexinol_90c", "flexinol_90c_plus10k", "flexinol_90c_thin", "flexinol_90c_thermal10")
#: The measurement noise and quantisation off (the truth alone).
QUIET = dict.fromkeys(
    "strain_noise_rms strain_quantum current_noise_rms_a current_quantum_a "
    "voltage_noise_rms_v voltage_quantum_v".split(),
    0.0,
)
#: SHA-256 of `_digest(preset)` with the main branch's extension before the grains family
#: (commit 06289bf), on this project's machine: 1200 steps through every input kind, a
#: cooling and a load event, and the final snapshot text.
BEFORE_GRAINS = {
    "flexinol_90c": "3bf328262f264b9c87bc5b558e748269971f3395fa681b2ac9f6ff32642d4514",
    "flexinol_90c_plus10k": "afcf250cd423271876010cfb83487d372eca10e84b0d66734240fac6fc65a286",
    "flexinol_90c_thin": "4d42ec5f3e5b2110a698370cc24ca835fdd98f851743384dab2fd74e1f23fee1",
    "flexinol_90c_thermal10": "b5b17e0a661982a16bf0c1e78230c6b8cf6f6d4aebc1c469d1ee528d517245c2",
}


def _digest(preset: str) -> str:
    p = Plant(seed=3, preset=preset)
    p.schedule_cooling(3.0, 1.6, 0.15)
    p.schedule_load(6.0, 1.0)
    u = np.concatenate([np.full(150, 0.45), np.linspace(0.1, 0.4, 150)])
    h = hashlib.sha256()
    for kind, scale, supply in (("current", 1.0, 0.0), ("voltage", 2.0, 0.0), ("power", 0.6, 0.0)):
        _update(h, p.run(u * scale, 0.03, input=kind, supply_v=supply))
    _update(h, p.run(np.clip(u * 0.5, 0.0, 1.0), 0.03, input="pwm", supply_v=5.0))
    h.update(p.snapshot().encode())
    return h.hexdigest()


def _update(h: hashlib._Hash, out: dict[str, np.ndarray]) -> None:
    for k in sorted(out):
        h.update(k.encode())
        h.update(np.ascontiguousarray(out[k]).tobytes())


def hold(plant: Plant, current: float, seconds: float) -> dict[str, float]:
    out = plant.run(np.full(round(seconds / 0.03), current), 0.03)
    return {k: float(v[-1]) for k, v in out.items()}


@pytest.mark.parametrize("preset", PREISACH)
def test_the_preisach_presets_are_bit_identical_to_before(preset):
    assert _digest(preset) == BEFORE_GRAINS[preset]


def test_presets_are_listed_by_family():
    assert Plant.presets() == [*PREISACH, *GRAINS]
    assert Plant.presets("grains") == list(GRAINS)
    assert Plant.presets("preisach") == list(PREISACH)
    with pytest.raises(SmactlError, match="unknown plant family 'foam'"):
        Plant.presets("foam")
    for name in GRAINS:
        p = Plant(preset=name)
        assert (p.family, p.memory_loops) == ("grains", 0)
        assert p.grain_count == Plant.preset_params(name)["grain_count"] >= 64
    assert (Plant().family, Plant().grain_count) == ("preisach", 0)
    # The grains' fields are parameters of the grains family only.
    assert not any(k.startswith("grain_") for k in Plant.preset_params("flexinol_90c"))
    with pytest.raises(SmactlError, match="unknown plant parameter 'grain_count'"):
        Plant(params={"grain_count": 64})
    assert Plant(params={"grain_count": 64}, preset="grains_90c").grain_count == 64
    with pytest.raises(SmactlError, match="grain_count"):
        Plant(params={"grain_count": 300}, preset="grains_90c")


def test_same_outputs_drives_and_disturbances_as_the_preisach_family():
    ref = Plant(preset="flexinol_90c")
    for name in GRAINS:
        p = Plant(preset=name, seed=2)
        for kind, u, supply in (("current", 0.4, 0.0), ("voltage", 1.0, 0.0), ("pwm", 0.1, 12.0)):
            s = p.step(u, 0.03, input=kind, supply_v=supply)
            assert s.keys() == ref.step(u, 0.03, input=kind, supply_v=supply).keys()
            assert not s["input_fault"]
        out = p.run([0.4, 0.41], 0.03, input="power", supply_v=0.0)
        assert out.keys() == ref.run([0.4], 0.03).keys()
    base, p = Plant(params=QUIET, preset="grains_90c"), Plant(params=QUIET, preset="grains_90c")
    p.schedule_load(5.0, 2.0)
    p.schedule_cooling(5.0, 2.0)
    a, b = hold(base, 0.3, 40.0), hold(p, 0.3, 40.0)
    assert (a["cooling_factor"], b["cooling_factor"]) == (1.0, 2.0)
    assert b["temperature_true_c"] < a["temperature_true_c"] - 10.0
    assert b["stress_pa"] > a["stress_pa"] + 30e6
    p.set_cooling(1.0)
    p.add_load(-2.0)
    assert p.spring_force_n == pytest.approx(base.spring_force_n)


@pytest.mark.parametrize("preset", GRAINS)
def test_major_loop_spans_the_stroke(preset):
    p = Plant(params=QUIET, preset=preset)
    low = 0.1 if preset == "grains_70c" else 0.15
    cold, hot, back = hold(p, low, 40.0), hold(p, 0.5, 40.0), hold(p, low, 40.0)
    assert (cold["xi"], hot["xi"], back["xi"]) == (1.0, 0.0, 1.0)
    span = cold["strain_true"] - hot["strain_true"]
    assert 0.038 < span < 0.044, span  # 0.0416 for every preset
    assert 130e6 < cold["stress_pa"] < 135e6 and 165e6 < hot["stress_pa"] < 175e6


def test_the_load_changes_the_minor_loop():
    """The same minor loop in current (from austenite: down to 0.29 A, up to 0.39 A, down,
    up), once as is and once with the spring's pre-load raised by 2 N (+39 MPa); compared: the
    loop's height in strain. Measured: grains_90c 0.0072 -> 0.0092, grains_90c_wide 0.0076 ->
    0.0079; the Preisach family changes too in current (flexinol_90c 0.0229 -> 0.0181: the
    loop sits elsewhere on the shifted transformation), so this is not what tells the families
    apart. What does is the effective temperature, where the Preisach family's loops are the
    same loop exactly and the grains' are not: the Rust test `minor_loops_are_not_congruent`
    (crates/smactl-core/src/plant/tests_grains.rs)."""

    def loop(preset: str, load: float) -> float:
        p = Plant(params=QUIET, preset=preset)
        p.add_load(load)
        hold(p, 0.5, 40.0)
        hold(p, 0.29, 40.0)
        hold(p, 0.39, 40.0)
        lo = hold(p, 0.29, 40.0)
        hi = hold(p, 0.39, 40.0)
        return lo["strain_true"] - hi["strain_true"]

    free, loaded = loop("grains_90c", 0.0), loop("grains_90c", 2.0)
    assert free > 0.005 and loaded - free > 0.001, (free, loaded)


def test_the_rate_limit_makes_a_fast_pulse_lag():
    """0.3 s at 2 A from cold: the grains' rate limit (2.5 /s) holds the transformation back
    against the same wire with a limit of 1000 /s."""

    def pulse(params: dict[str, float]) -> float:
        p = Plant(params={**QUIET, **params}, preset="grains_90c")
        hold(p, 0.15, 5.0)
        return float(p.run(np.full(30, 2.0), 0.01)["xi"][-1])

    limited, free = pulse({}), pulse({"grain_rate_per_s": 1000.0})
    assert limited > free + 0.1, (limited, free)


def test_snapshot_restores_bit_for_bit_through_python_and_the_backend():
    p = Plant(preset="grains_90c_wide", seed=4)
    p.schedule_load(2.0, 1.0)
    p.run(np.full(100, 0.4), 0.03)
    snap = p.snapshot()
    q = Plant.from_snapshot(snap)
    u = np.linspace(0.2, 0.45, 200)
    a, b = p.run(u, 0.03), q.run(u, 0.03)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    doc = json.loads(snap)
    del doc["grains"]
    with pytest.raises(SmactlError, match="grains family"):
        Plant.from_snapshot(json.dumps(doc))
    backend = SimBackend({"w": PlantConfig(preset="grains_70c", seed=5)})
    backend.open(["w"])
    backend.command({"w": 0.3})
    backend.advance(1.5)
    state = backend.snapshot()
    backend.advance(3.0)
    after = backend.last_sample("w")
    backend.restore(state)
    backend.advance(3.0)
    assert backend.last_sample("w") == after


def test_a_plant_file_names_a_grains_preset(tmp_path: Path):
    assert load_plant("grains_90c") == PlantConfig(preset="grains_90c")
    f = tmp_path / "grainy.toml"
    f.write_text('preset = "grains_90c"\n[params]\ngrain_count = 64\ngrain_seed = 9\n')
    cfg = load_plant(str(f))
    assert cfg.effective_params()["grain_count"] == 64.0
    f.write_text('preset = "flexinol_90c"\n[params]\ngrain_count = 64\n')
    with pytest.raises(Exception, match="grain_count"):
        load_plant(str(f))


def test_smactl_sim_steps_runs_on_the_grain_wire(tmp_path: Path):
    model = builtin_model_path()
    assert model is not None
    out = tmp_path / "steps.mcap"
    args = ["sim", "steps", "--plant", "grains_90c", "--model", str(model), "--quiet"]
    assert main([*args, "--duration", "120", "--out", str(out)]) == 0
    a = RunData.from_mcap(out).actuator()
    assert set(a.state["fault"]) == {"none"}
    strain = np.asarray(a.state["strain"], dtype=float)
    assert np.nanmax(strain) - np.nanmin(strain) > 0.01  # it moved the wire


def test_identification_runs_on_the_grain_wire():
    """The whole identification, as a user would run it on a simulated wire, with a reduced
    protocol (4 curves per family, 30 s settles, 4 LM starts). Its check (predicting in open
    loop as in operation) scored 0.0022 strain RMS for seed 7 (the same protocol on
    flexinol_90c: 0.0011)."""
    lo, hi = current_range(thermal_for_plant("grains_90c"))
    settings = IdentifySettings(i_min_a=lo, i_max_a=hi, levels=4, settle_s=30.0, starts=4)
    result = identify_simulated("grains_90c", 7, settings)
    search = json.loads(result.model.to_json())["provenance"]["latent_heat"]
    best = min(search["check_rms"])
    assert best == search["check_rms"][search["candidates_j_per_g"].index(search["chosen_j_per_g"])]
    assert 0.0 < best < 0.004, search


@pytest.mark.parametrize("preset", GRAINS)
def test_the_explicit_coupling_converges_with_the_substep(preset):
    """90 s of a 0.05 Hz sine after a hot start: 1 ms substeps against 0.1 ms ones. Measured:
    at most 0.023 K, 0.0009 of xi and 4e-5 of strain apart."""
    u = 0.35 + 0.1 * np.sin(np.arange(3000) * 0.03 * 2 * np.pi * 0.05)
    u[:200] = 0.6
    a, b = (Plant(params={"max_substep_s": h}, preset=preset).run(u, 0.03) for h in (1e-3, 1e-4))
    assert np.ptp(a["xi"]) > 0.5  # it went through the transformation
    assert np.max(np.abs(a["temperature_true_c"] - b["temperature_true_c"])) < 0.05
    assert np.max(np.abs(a["xi"] - b["xi"])) < 0.002
    assert np.max(np.abs(a["strain_true"] - b["strain_true"])) < 1e-4


@settings(max_examples=25, deadline=None)
@given(
    preset=st.sampled_from(GRAINS),
    steps=st.lists(
        st.tuples(
            st.sampled_from(["current", "voltage", "pwm", "power"]),
            st.floats(-1.0, 3.0),
            st.floats(0.0, 0.5),
        ),
        min_size=1,
        max_size=40,
    ),
)
def test_any_inputs_keep_the_grain_wire_physical_and_restorable(preset, steps):
    p = Plant(preset=preset, seed=1)
    for kind, u, dt in steps:
        s = p.step(u, dt, input=kind, supply_v=12.0 if kind == "pwm" else 0.0)
        assert 0.0 <= s["xi"] <= 1.0
        assert math.isfinite(s["strain_true"]) and -100.0 < s["temperature_true_c"] < 1300.0
    q = Plant.from_snapshot(p.snapshot())
    assert q.step(0.4, 0.03) == p.step(0.4, 0.03)
