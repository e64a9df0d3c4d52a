"""The simulated plant (smactl._core.Plant): behaviour, determinism, bindings, and the Rust
step held to the NumPy reference twin (tests/reference.py, PlantModel) to 1e-9 relative."""

import json
import math
import random
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl._core import Plant, SmactlError

import reference as ref

QUIET = {
    "strain_noise_rms": 0.0,
    "strain_quantum": 0.0,
    "current_noise_rms_a": 0.0,
    "current_quantum_a": 0.0,
    "voltage_noise_rms_v": 0.0,
    "voltage_quantum_v": 0.0,
}
TRUTH = ("strain_true", "temperature_true_c", "xi", "resistance_true_ohm", "stress_pa")


def close(a: float, b: float, rel: float = 1e-9) -> bool:
    return abs(a - b) <= rel * max(1e-12, abs(a), abs(b))


def hold(plant: Plant, current: float, seconds: float, dt: float = 0.03) -> dict:
    s = plant.step(current, 0.0)
    for _ in range(round(seconds / dt)):
        s = plant.step(current, dt)
    return s


# ---- against the reference ----------------------------------------------------------------


def compare(preset: str, segments, dt: float, substep: float, events=()) -> tuple[int, int, float]:
    """Drives both implementations through `segments` of (target current, steps), each step
    moving the current 20 % of the way to the target; returns how many steps moved xi, the most
    open minor loops seen and the xi range covered."""
    plant = Plant(params={**QUIET, "max_substep_s": substep}, preset=preset)
    model = ref.PlantModel(plant.params())
    for kind, t, value in events:
        getattr(plant, f"schedule_{kind}")(t, value)
        getattr(model, f"schedule_{kind}")(t, value)
    current, moved, xi_prev, loops, xis = 0.15, 0, 1.0, 0, []
    for target, steps in segments:
        for _ in range(steps):
            current += 0.2 * (target - current)
            a = plant.step(current, dt)
            b = model.step(current, dt)
            for key in TRUTH:
                assert close(a[key], b[key]), (key, a[key], b[key], a["t"])
            moved += a["xi"] != xi_prev
            xi_prev = a["xi"]
            loops = max(loops, plant.memory_loops)
            xis.append(a["xi"])
    return moved, loops, max(xis) - min(xis)


segment = st.tuples(st.floats(0.1, 0.55), st.integers(1, 25))


@settings(max_examples=200, deadline=None)
@given(
    preset=st.sampled_from(Plant.presets("preisach")),
    segments=st.lists(segment, min_size=1, max_size=12),
    dt=st.floats(0.02, 0.5),
    substep=st.sampled_from([0.005, 0.01, 0.02]),
    cooling=st.floats(0.5, 2.5),
    load=st.floats(-1.5, 1.5),
    t_event=st.floats(0.0, 20.0),
)
def test_plant_matches_reference_on_random_currents(
    preset, segments, dt, substep, cooling, load, t_event
):
    events = (("cooling", t_event, cooling), ("load", t_event * 0.5, load))
    compare(preset, segments, dt, substep, events)


@pytest.mark.parametrize("seed", range(4))
def test_plant_matches_reference_through_minor_loops(seed):
    # Long random walks across the whole transformation, so that the comparison covers both
    # branches, reversals inside them, nested minor loops and their wiping-out.
    rng = random.Random(seed)
    segments = [(rng.uniform(0.3, 0.5), rng.randint(10, 60)) for _ in range(60)]
    moved, loops, span = compare("flexinol_90c", segments, 0.1, 0.01, (("load", 30.0, 0.7),))
    assert moved > 100 and loops >= 1 and span > 0.8, (moved, loops, span)


def test_reference_kinetics_close_minor_loops():
    p = Plant.preset_params("flexinol_90c")
    h = ref.PlantHysteresis(p, 20.0)
    f_max = h.update(98.0)
    f_start = h.update(78.0)
    h.update(95.0)
    assert h.update(78.0) == pytest.approx(f_start, abs=1e-15)
    assert h.update(98.0) == pytest.approx(f_max, abs=1e-15)


# ---- behaviour ----------------------------------------------------------------------------


def test_heating_contracts_and_cooling_returns():
    p = Plant(seed=1)
    cold = hold(p, 0.15, 30.0)
    assert cold["strain_true"] > 0.04 and cold["xi"] == 1.0
    hot = hold(p, 0.5, 20.0)
    assert hot["strain_true"] < 0.01 and hot["xi"] < 0.01
    assert hot["temperature_true_c"] > 100.0
    back = hold(p, 0.15, 60.0)
    assert back["xi"] == 1.0
    assert back["strain_true"] == pytest.approx(cold["strain_true"], abs=1e-5)
    # The measured strain is the truth plus about 4e-4 RMS of camera noise, quantised.
    assert abs(back["strain"] - back["strain_true"]) < 3e-3
    assert back["strain"] / 1e-4 == pytest.approx(round(back["strain"] / 1e-4), abs=1e-6)


def test_deterministic_by_seed_and_truth_independent_of_seed():
    currents = np.linspace(0.15, 0.5, 800)
    a = Plant(seed=7).run(currents, 0.03)
    b = Plant(seed=7).run(currents, 0.03)
    c = Plant(seed=8).run(currents, 0.03)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["strain"], c["strain"])
    assert np.array_equal(a["strain_true"], c["strain_true"])


def test_nan_command_is_zero_current_and_flagged():
    p, twin = Plant(seed=2), Plant(seed=2)
    hold(p, 0.4, 3.0)
    hold(twin, 0.4, 3.0)
    for bad in (math.nan, math.inf, -math.inf):
        s = p.step(bad, 0.03)
        z = twin.step(0.0, 0.03)
        assert s["input_fault"] and not z["input_fault"]
        assert s["current_true_a"] == 0.0
        assert s["temperature_true_c"] == z["temperature_true_c"]
    r = p.run([0.3, math.nan, 0.3], 0.03)
    assert r["input_fault"].tolist() == [False, True, False]
    assert r["current_true_a"][1] == 0.0


def test_run_returns_arrays_equal_to_steps():
    currents = [0.2, 0.45, 0.5, 0.3]
    a, b = Plant(seed=3), Plant(seed=3)
    r = a.run(np.array(currents), 0.03)
    steps = [b.step(i, 0.03) for i in currents]
    assert isinstance(r["strain"], np.ndarray) and r["strain"].dtype == np.float64
    for key in r:
        assert r[key].tolist() == [s[key] for s in steps], key
    assert Plant(seed=3).run(currents, 0.03)["t"].tolist() == r["t"].tolist()


def test_run_releases_the_gil():
    plant = Plant()
    currents = np.full(20_000, 0.4)
    counter = [0]
    at_return = []

    def worker():
        plant.run(currents, 0.03)
        at_return.append(counter[0])

    th = threading.Thread(target=worker)
    th.start()
    while th.is_alive():
        counter[0] += 1
    th.join()
    # The main thread kept running Python while the worker was inside run().
    assert at_return[0] > 1000, at_return


def test_snapshot_restores_bit_for_bit():
    p = Plant(seed=11)
    p.schedule_cooling(2.0, Plant.TUBE_REMOVED_FACTOR, Plant.TUBE_REMOVED_FLUCTUATION)
    p.run(np.full(200, 0.45), 0.03)
    snap = p.snapshot()
    json.loads(snap)
    q = Plant.from_snapshot(snap)
    r = Plant()
    r.restore(snap)
    rest = np.full(300, 0.3)
    a, b, c = p.run(rest, 0.03), q.run(rest, 0.03), r.run(rest, 0.03)
    for key in a:
        assert np.array_equal(a[key], b[key]) and np.array_equal(a[key], c[key]), key
    with pytest.raises(SmactlError, match="snapshot"):
        Plant.from_snapshot(snap.replace('"format":1', '"format":2'))
    copy = p.copy()
    assert copy.step(0.3, 0.03) == p.step(0.3, 0.03)


def test_params_presets_and_validation():
    assert Plant.presets()[0] == "flexinol_90c"
    d = Plant().params()
    assert d == Plant.preset_params("flexinol_90c")
    assert d["diameter_m"] == pytest.approx(0.254e-3)
    assert Plant(params=d).params() == d
    thin = Plant(preset="flexinol_90c_thin").params()
    assert thin["diameter_m"] < d["diameter_m"]
    assert Plant(params={"h_ref_w_per_m2_k": 60}).params()["h_ref_w_per_m2_k"] == 60.0
    with pytest.raises(SmactlError, match="unknown plant parameter 'colour'"):
        Plant(params={"colour": 1.0})
    with pytest.raises(SmactlError, match="diameter_m"):
        Plant(params={"diameter_m": -1.0})
    with pytest.raises(SmactlError, match="finite"):
        Plant(params={"eps_l": math.nan})
    with pytest.raises(SmactlError, match="ms_c < as_c"):
        Plant(params={"ms_c": 95.0})
    with pytest.raises(SmactlError, match="unknown plant preset"):
        Plant(preset="nitinol")


def test_disturbances_are_scheduled_and_act():
    base, p = Plant(params=QUIET), Plant(params=QUIET)
    p.schedule_load(5.0, 1.0)
    p.schedule_cooling(5.0, 2.0)
    assert p.events() == [(5.0, "load", 1.0, 0.0), (5.0, "cooling", 2.0, 0.0)]
    a, b = hold(base, 0.3, 40.0), hold(p, 0.3, 40.0)
    assert b["cooling_factor"] == 2.0 and a["cooling_factor"] == 1.0
    assert b["temperature_true_c"] < a["temperature_true_c"] - 10.0
    assert b["stress_pa"] > a["stress_pa"] + 15e6
    assert p.spring_force_n == pytest.approx(base.spring_force_n + 1.0)
    with pytest.raises(SmactlError, match="cooling factor"):
        p.set_cooling(0.0)
    with pytest.raises(SmactlError, match="finite"):
        p.schedule_load(math.nan, 1.0)
    p.set_cooling(1.0)
    p.add_load(-1.0)
    assert p.cooling_factor == 1.0


def test_dead_band_excursions_leave_the_wire_as_it_was():
    p = Plant(params=QUIET)
    current = 0.15
    hold(p, current, 20.0)
    while p.xi > 0.5:
        current += 0.005
        hold(p, current, 20.0)
    current -= 0.01
    hold(p, current, 60.0)
    xi0, strain0 = p.xi, p.strain_true
    for _ in range(200):
        hold(p, current + 0.005, 0.48)
        hold(p, current - 0.005, 0.48)
    hold(p, current, 120.0)
    assert p.xi == xi0
    assert p.strain_true == pytest.approx(strain0, abs=1e-9)
