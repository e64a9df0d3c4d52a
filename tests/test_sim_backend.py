"""The `sim` DAQ backend: simulated and real-time clocks, determinism, faults, disturbances."""

import math
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.daq.base import DaqBackend, DaqError, Sample
from smactl.daq.sim import PlantConfig, SimBackend, load_plant


def run_for(backend: SimBackend, seconds: float, dt: float = 0.03) -> Sample:
    for _ in range(round(seconds / dt)):
        backend.advance(dt)
    return backend.read()


def test_implements_the_protocol_and_is_simulated_by_default():
    b = SimBackend()
    assert isinstance(b, DaqBackend)
    assert b.hardware is False
    assert SimBackend(realtime=True).hardware is True


def test_heat_contracts_cool_returns():
    b = SimBackend(seed=1)
    b.open(["left", "right"])
    s0 = b.read()
    assert s0.t == 0.0 and set(s0.actuators) == {"left", "right"}
    b.command({"left": 0.5, "right": 0.15})
    s = run_for(b, 20.0)
    assert s.t == pytest.approx(0.03 * round(20.0 / 0.03))
    left, right = s.actuators["left"], s.actuators["right"]
    assert left.strain_true < 0.01 < 0.04 < right.strain_true
    assert left.temperature_true_c > 100.0 > 40.0 > right.temperature_true_c
    assert left.t == pytest.approx(s.t)
    assert abs(left.strain - left.strain_true) < 3e-3
    assert left.current_a == pytest.approx(0.5, abs=5e-3)
    assert 1.5 < left.resistance_ohm < 2.5
    b.command({"left": 0.15})
    s = run_for(b, 60.0)
    assert s.actuators["left"].strain_true > 0.04
    # The right wire kept its own command all along.
    assert s.actuators["right"].current_a == pytest.approx(0.15, abs=5e-3)
    b.close()


def test_deterministic_by_seed_and_actuators_get_distinct_noise():
    def trace(seed: int) -> list[tuple[float, float]]:
        b = SimBackend(seed=seed)
        b.open(["a", "b"])
        b.command({"a": 0.45, "b": 0.45})
        out = []
        for _ in range(300):
            b.advance(0.03)
            s = b.read().actuators
            out.append((s["a"].strain, s["b"].strain))
        return out

    one, again, other = trace(5), trace(5), trace(6)
    assert one == again
    assert one != other
    assert any(a != b for a, b in one)  # same command, different noise per actuator
    assert SimBackend(seed=5).actuator_seed("a") != SimBackend(seed=5).actuator_seed("b")


def test_nan_command_means_zero_current_and_is_counted():
    b = SimBackend(plants={"w": {"params": {"current_noise_rms_a": 0.0}}})
    b.open(["w"])
    b.command({"w": 0.4})
    run_for(b, 2.0)
    b.command({"w": math.nan})
    s = run_for(b, 0.3)
    assert s.actuators["w"].current_a == pytest.approx(0.0, abs=1e-4)
    assert b.input_faults["w"] == 10
    assert b.last_sample("w")["input_fault"] is True
    assert math.isfinite(s.actuators["w"].strain)


def test_per_actuator_settings_and_disturbances():
    plants = {
        "steady": PlantConfig(seed=3),
        "disturbed": {
            "seed": 3,
            "cooling": [(5.0, 2.0), (30.0, 1.6, 0.15)],
            "load": [(5.0, 1.0)],
        },
        "thin": {"preset": "flexinol_90c_thin"},
    }
    b = SimBackend(plants=plants)
    b.open(["steady", "disturbed", "thin"])
    b.command({"steady": 0.3, "disturbed": 0.3, "thin": 0.3})
    s = run_for(b, 25.0).actuators
    assert s["disturbed"].temperature_true_c < s["steady"].temperature_true_c - 10.0
    assert b.last_sample("disturbed")["stress_pa"] > b.last_sample("steady")["stress_pa"]
    # 0.3 A fully contracts the thin wire but not the standard one.
    assert s["thin"].strain_true < 0.01 < s["steady"].strain_true
    assert len(b.plant("disturbed").events()) == 3
    run_for(b, 10.0)
    assert b.last_sample("disturbed")["cooling_factor"] != 2.0


def test_errors_are_daq_errors_with_reasons():
    with pytest.raises(DaqError, match="unknown plant setting"):
        SimBackend(plants={"a": {"colour": "red"}})
    b = SimBackend(plants={"a": {"preset": "nope"}})
    with pytest.raises(DaqError, match=r"'a'.*unknown plant preset"):
        b.open(["a"])
    with pytest.raises(DaqError, match="not opened"):
        SimBackend(plants={"ghost": {}}).open(["a"])
    with pytest.raises(DaqError, match="not opened"):
        SimBackend(sensors={"ghost": {}}).open(["a"], ["shaft"])
    b = SimBackend()
    with pytest.raises(DaqError, match="not open"):
        b.read()
    b.open(["a"])
    with pytest.raises(DaqError, match="unknown actuator"):
        b.command({"b": 0.2})
    with pytest.raises(ValueError, match="dt"):
        b.advance(-1.0)
    with pytest.raises(DaqError, match="cooling event"):
        x = SimBackend(plants={"a": {"cooling": [(1.0,)]}})
        x.open(["a"])


def test_close_zeroes_and_is_idempotent():
    b = SimBackend()
    b.open(["a"])
    b.command({"a": 0.5})
    snap = b.snapshot()
    b.close()
    b.close()
    assert snap["commands"] == {"a": 0.5}
    with pytest.raises(DaqError, match="closed"):
        b.read()
    with pytest.raises(DaqError, match="closed"):
        b.command({"a": 0.1})


def test_snapshot_restore_continues_identically():
    a = SimBackend(seed=9)
    a.open(["w"])
    a.command({"w": 0.45})
    run_for(a, 3.0)
    snap = a.snapshot()
    b = SimBackend(seed=123)
    b.open(["w"])
    b.restore(snap)
    assert b.t == a.t
    sa, sb = run_for(a, 3.0), run_for(b, 3.0)
    assert sa == sb


def test_realtime_follows_the_monotonic_clock():
    b = SimBackend(realtime=True)
    b.open(["w"])
    b.command({"w": 0.5})
    start = time.monotonic()
    time.sleep(0.3)
    s = b.read()
    elapsed = time.monotonic() - start
    assert 0.3 <= s.t <= elapsed + 0.05
    assert s.actuators["w"].temperature_true_c > 22.0
    t_before = b.read().t
    b.advance(100.0)  # real time: advance() does nothing
    assert b.read().t < t_before + 1.0
    b.close()


@settings(max_examples=50, deadline=None)
@given(
    commands=st.lists(
        st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0.0, 0.6)),
        min_size=1,
        max_size=30,
    ),
    dt=st.floats(0.0, 0.2),
)
def test_any_command_sequence_keeps_readings_finite(commands, dt):
    b = SimBackend()
    b.open(["w"])
    for c in commands:
        b.command({"w": c})
        b.advance(dt)
        s = b.read().actuators["w"]
        assert math.isfinite(s.strain) and math.isfinite(s.strain_true)
        assert math.isfinite(s.temperature_true_c) and math.isfinite(s.current_a)
    bad = sum(not (math.isfinite(c) and abs(c) <= 2.0) for c in commands)
    assert b.input_faults["w"] == bad


def test_options_model_validates_config_tables():
    opts = {
        "seed": 4,
        "plants": {"w": {"preset": "flexinol_90c_thin", "cooling": [[10.0, 1.6, 0.15]]}},
    }
    SimBackend.Options.model_validate(opts)
    b = SimBackend(**opts)
    b.open(["w"])
    assert b.plant("w").events() == [(10.0, "cooling", 1.6, 0.15)]
    with pytest.raises(ValueError, match="colour"):
        SimBackend.Options.model_validate({"plants": {"w": {"colour": 1}}})
    with pytest.raises(ValueError, match="seed"):
        SimBackend.Options.model_validate({"seed": -1})


def test_a_wire_from_the_command_line_is_a_preset_or_a_file(tmp_path):
    assert load_plant("flexinol_90c_thin") == PlantConfig(preset="flexinol_90c_thin")
    (tmp_path / "w.json").write_text('{"preset": "flexinol_90c_plus10k", "params": {"af_c": 115}}')
    (tmp_path / "w.toml").write_text("[params]\ndiameter_m = 2e-4\nlength_m = 0.05\n")
    j, t = load_plant(str(tmp_path / "w.json")), load_plant(str(tmp_path / "w.toml"))
    assert j == PlantConfig(preset="flexinol_90c_plus10k", params={"af_c": 115.0})
    assert j.effective_params()["af_c"] == 115.0 and j.effective_params()["as_c"] == 100.0
    assert t.preset == "flexinol_90c" and t.effective_params()["length_m"] == 0.05
    assert t.describe() == "flexinol_90c (diameter_m=0.0002, length_m=0.05)"
    assert t.info("plant") == {
        "plant": "flexinol_90c",
        "params": {"diameter_m": 2e-4, "length_m": 0.05},
    }
    assert PlantConfig().info() == {"preset": "flexinol_90c"}
    assert PlantConfig.of("flexinol_90c_thin") == load_plant("flexinol_90c_thin")
    assert PlantConfig.of(t) is t
    # The backend builds the plant from the same config.
    b = SimBackend({"w": t})
    b.open(["w"])
    assert b.plant_config("w") is t and b.plant("w").params()["diameter_m"] == 2e-4
    b.close()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"params": {"diameter_m": 2e-4, "bogus": 1}}', "unknown plant parameter 'bogus'"),
        ('{"params": {"diameter_m": -1}}', "diameter_m must be > 0, got -1"),
        ('{"params": {"diameter_m": "thin"}}', "`params` maps parameter names to numbers"),
        ('{"params": {"diameter_m": true}}', "`params` maps parameter names to numbers"),
        ('{"preset": "nope"}', "unknown plant preset 'nope'"),
        ('{"preset": 3}', "`preset` is a preset name, got 3"),
        ('{"seed": 3}', "unknown key(s) ['seed']"),
        ("[1, 2]", "a plant file holds an object"),
        ("{not json", "cannot read the plant file"),
    ],
)
def test_a_bad_plant_file_is_refused_naming_the_file_and_the_cause(tmp_path, text, message):
    path = tmp_path / "wire.json"
    path.write_text(text)
    with pytest.raises(DaqError) as e:
        load_plant(str(path))
    assert str(path) in str(e.value) and message in str(e.value)


def test_an_unknown_plant_name_lists_the_presets():
    with pytest.raises(
        DaqError, match=r"'nope': neither a plant preset \(flexinol_90c, .*\) nor a file"
    ):
        load_plant("nope")
