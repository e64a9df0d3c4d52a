"""Disturbance scenarios as data (smactl.experiments.scenarios): the spec validated with errors
that name the key and the value, seeded variations reproducible and within their documented
widths, the events reaching a third-party simulated backend through its optional
`schedule_disturbances`, the experiments' default scenario unchanged, and `smactl evaluate`
over a tiny grid writing its table, JSON and CSV with the floor's ratios."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl import _core, experiments
from smactl.cli import main
from smactl.daq.plugins import create_backend
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.experiments import scenarios
from smactl.experiments.report import metrics_for_run
from smactl.experiments.scenarios import ScenarioError, WireScale
from smactl.identify import load_default_model
from smactl.runlog import RunData

MODEL = Path(__file__).resolve().parents[1] / "python" / "smactl" / "data" / "default_model.json"
REF = WireScale.of_params(_core.Plant.preset_params("flexinol_90c"))


# -- the spec --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ({"name": "x", "coolin": []}, ["coolin = []: unknown key (allowed: name, notes, cooling,"]),
        ({"name": "x", "cooling": [{"t_s": 1, "factor": 0}]}, ["cooling[0].factor", "0"]),
        ({"name": "x", "cooling": [{"t_s": 1, "factor": 9}]}, ["cooling[0].factor", "5"]),
        ({"name": "x", "cooling": [{"t_s": -1, "factor": 1}]}, ["cooling[0].t_s", "-1"]),
        (
            {"name": "x", "cooling_wave": [{"amplitude": 1.5, "period_s": 17}]},
            ["cooling_wave[0].amplitude", "1.5", "0.9"],
        ),
        (
            {"name": "x", "cooling_wave": [{"amplitude": 0.3, "period_s": 2, "step_s": 1}]},
            ["cooling_wave[0]", "quarter of period_s"],
        ),
        (
            {
                "name": "x",
                "cooling_wave": [{"start_s": 9, "end_s": 5, "amplitude": 0.3, "period_s": 17}],
            },
            ["end_s (5) must be after start_s (9)"],
        ),
        ({"name": "x", "load": [{"t_s": 1}]}, ["load[0]", "exactly one of delta_mpa and stage_n"]),
        ({"name": "x", "load": [{"t_s": 1, "delta_mpa": 40, "stage_n": 1}]}, ["exactly one"]),
        ({"name": "x", "load": [{"t_s": 1, "delta_mpa": 900}]}, ["load[0].delta_mpa", "900"]),
        ({"name": "x", "vary": {"load": 2}}, ["vary.load", "2"]),
        ({"name": "x", "vary": {"phse": True}}, ["vary.phse"]),
        ({"name": "a b"}, ["name", "'a b'"]),
        ({"notes": "no name"}, ["name", "missing"]),
    ],
)
def test_a_bad_spec_is_refused_naming_the_key_and_value(doc: dict, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as e:
        scenarios.parse(doc, "my.toml")
    text = str(e.value)
    assert text.startswith("my.toml: not a valid scenario: "), text
    for w in words:
        assert w in text, (w, text)


@settings(max_examples=60, deadline=None)
@given(
    factor=st.floats(-10, 10, allow_nan=False),
    amplitude=st.floats(-1, 2, allow_nan=False),
    mpa=st.floats(-1000, 1000, allow_nan=False),
)
def test_values_are_accepted_exactly_within_their_documented_ranges(
    factor: float, amplitude: float, mpa: float
) -> None:
    doc = {
        "name": "h",
        "cooling": [{"t_s": 1.0, "factor": factor}],
        "cooling_wave": [{"start_s": 5.0, "amplitude": amplitude, "period_s": 17.0}],
        "load": [{"t_s": 2.0, "delta_mpa": mpa}],
    }
    bad = {
        "cooling[0].factor": not 0 < factor <= 5,
        "cooling_wave[0].amplitude": not 0 <= amplitude <= 0.9,
        "load[0].delta_mpa": not -300 <= mpa <= 300,
    }
    if not any(bad.values()):
        d = scenarios.parse(doc).realise(None, REF, 30.0)
        assert d.cooling[0] == (1.0, factor, 0.0) and d.load[0][0] == 2.0
        return
    with pytest.raises(ScenarioError) as e:
        scenarios.parse(doc)
    for key, wrong in bad.items():
        assert (f"{key} = " in str(e.value)) == wrong, (key, str(e.value))


def test_scenario_files_and_their_errors(tmp_path: Path) -> None:
    good = tmp_path / "s.toml"
    good.write_text('name = "mine"\n[[load]]\nt_s = 20.0\ndelta_mpa = 40.0\n')
    s = scenarios.load(str(good))
    assert s.name == "mine" and s.source == str(good) and not s.varies
    assert s.realise(5, REF, 60).load == ((20.0, 40e6 * REF.area_m2),)
    broken = tmp_path / "b.toml"
    broken.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"b.toml: cannot read the scenario"):
        scenarios.load(str(broken))
    listed = tmp_path / "l.json"
    listed.write_text("[1, 2]")
    with pytest.raises(ScenarioError, match=r"l.json: a scenario holds a table \(TOML\) or an"):
        scenarios.load(str(listed))
    with pytest.raises(ScenarioError, match=r"neither a built-in one \(none, tube-stage"):
        scenarios.load("tube")


def test_every_builtin_scenario_is_valid_and_documented() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "experiments.md").read_text()
    for name in scenarios.BUILTIN:
        s = scenarios.load(name)
        assert s.name == name and s.notes
        assert f"`{name}`" in doc, name


# -- realisation -----------------------------------------------------------------------------


def test_the_nominal_wave_and_load_are_the_documented_formulas() -> None:
    s = scenarios.load("wave-load")
    d = s.realise(None, REF, 40.0)
    ts = np.array([e[0] for e in d.cooling])
    np.testing.assert_allclose(ts, np.arange(5.0, 40.0, 0.5), rtol=0, atol=1e-12)
    want = 1 + 0.3 * np.sin(2 * np.pi * (ts - 5.0) / 17.0)
    np.testing.assert_allclose([e[1] for e in d.cooling], want, rtol=1e-12)
    # +40 MPa on the 0.254 mm wire: 40e6 pi (0.254e-3)^2 / 4 = 2.027 N.
    assert d.load == ((20.0, pytest.approx(2.0268, rel=1e-4)),)


def test_a_wave_with_an_end_goes_back_to_undisturbed() -> None:
    s = scenarios.parse(
        {
            "name": "w",
            "cooling_wave": [{"start_s": 2, "end_s": 6, "amplitude": 0.2, "period_s": 4}],
        }
    )
    d = s.realise(None, REF, 30.0)
    assert [e[0] for e in d.cooling] == [2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0]
    assert d.cooling[-1] == (6.0, 1.0, 0.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**64 - 1), duration=st.floats(30.0, 200.0))
def test_seeded_variations_are_reproducible_and_within_their_widths(
    seed: int, duration: float
) -> None:
    s = scenarios.load("wave-load")
    a, b = s.realise(seed, REF, duration), s.realise(seed, REF, duration)
    assert a == b  # the same seed, the same events
    assert a != s.realise(seed ^ 1, REF, duration)
    nominal = s.realise(None, REF, duration)
    ((t_load, n_load),) = a.load
    assert abs(t_load - 20.0) <= 3.0 and abs(n_load / nominal.load[0][1] - 1) <= 0.25 + 1e-12
    assert all(e[0] >= 0.0 and e[0] < duration for e in a.cooling)
    assert abs(a.cooling[0][0] - 5.0) <= 3.0
    factors = np.array([e[1] for e in a.cooling])
    assert factors.min() >= 1 - 0.35 - 1e-12 and factors.max() <= 1 + 0.35 + 1e-12
    steps = np.diff([e[0] for e in a.cooling])
    np.testing.assert_allclose(steps, 0.5, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**64 - 1))
def test_a_scenario_without_variations_ignores_the_seed(seed: int) -> None:
    s = scenarios.load("tube-stage")
    assert s.realise(seed, REF, 170.0) == s.realise(None, REF, 170.0)


@pytest.mark.parametrize("plant", ["flexinol_90c", "flexinol_90c_thin"])
def test_the_disturbed_sine_keeps_its_events(plant: str) -> None:
    """The default scenario of sine-0.05hz-disturbed is the schedule it had hard-coded: the
    tube removed at 50 s (x1.2, 15 %), the stage +1 N at 90 s and back at 130 s, scaled to the
    wire's spring as `stage_loads` scales it (bit for bit)."""
    exp = experiments.define("sine-0.05hz-disturbed")
    assert exp.scenario == "tube-stage"
    wire = PlantConfig.of(plant)
    d = scenarios.load(exp.scenario).realise(1, WireScale.of_params(wire.effective_params()), 170)
    assert d.cooling == ((50.0, 1.2, 0.15),)
    assert d.load == experiments.stage_loads(((90.0, 1.0), (130.0, -2.0)), wire)


# -- the hook: a third-party simulated backend ---------------------------------------------


def test_a_scenario_reaches_a_plugin_backend_through_its_hook(tmp_path: Path) -> None:
    model = load_default_model()
    rig = create_backend("scenario_rig:PlantRig", {"seed": 3})
    res = experiments.run(
        "sine-0.05hz",
        "anpmpc",
        model,
        tmp_path / "d.mcap",
        seed=4,
        scenario="wave-load",
        duration_s=30.0,
        backend=rig,
    )
    scale = WireScale.of_diameter(model.thermal.diameter_m)
    want = scenarios.load("wave-load").realise(4, scale, res.samples * experiments.TS)
    assert rig.received == [(experiments.ACTUATOR, list(want.cooling), list(want.load))]
    run = RunData.from_mcap(res.path)
    logged = json.loads(run.attachments["scenario.json"])
    assert logged["events"] == json.loads(json.dumps(want.to_json()))
    assert run.run_info["scenario"] == "wave-load"
    assert run.run_info["plant"] == "scenario_rig:PlantRig"
    # The plant got them: its cooling is the last event's, its spring carries the load.
    plant = rig.plants[experiments.ACTUATOR]
    assert plant.cooling_factor == pytest.approx(want.cooling[-1][1], rel=1e-12)
    calm = create_backend("scenario_rig:PlantRig", {"seed": 3})
    experiments.run(
        "sine-0.05hz",
        "anpmpc",
        model,
        tmp_path / "calm.mcap",
        seed=4,
        scenario="none",
        duration_s=30.0,
        backend=calm,
    )
    assert calm.received == []
    spring = plant.spring_force_n - calm.plants[experiments.ACTUATOR].spring_force_n
    assert spring > 0.5 * want.load[0][1]
    # The oracle runs on it too, reading the samples' strain_true.
    floor = create_backend("scenario_rig:PlantRig", {"seed": 3})
    experiments.run(
        "sine-0.05hz",
        "oracle",
        model,
        tmp_path / "o.mcap",
        seed=4,
        scenario="wave-load",
        duration_s=30.0,
        backend=floor,
    )
    f = metrics_for_run(RunData.from_mcap(tmp_path / "o.mcap"))
    assert 0 < f["rms"] < 0.01


def test_a_plugin_without_the_hook_runs_undisturbed_only(tmp_path: Path) -> None:
    model = load_default_model()
    plain = create_backend("scenario_rig:PlainRig", {})
    experiments.run("sine-0.05hz", "pid", model, tmp_path / "a.mcap", duration_s=3.0, backend=plain)
    with pytest.raises(ValueError, match=r"scenario_rig:PlainRig has no schedule_disturbances"):
        experiments.run(
            "sine-0.05hz-disturbed",
            "pid",
            model,
            tmp_path / "b.mcap",
            duration_s=3.0,
            backend=create_backend("scenario_rig:PlainRig", {}),
        )


def test_the_sim_backend_takes_the_hook_after_open() -> None:
    b = SimBackend({"w": {"seed": 1}})
    b.open(["w"])
    b.schedule_disturbances("w", [(0.06, 1.5, 0.0)], [(0.06, 0.7)])
    for _ in range(4):
        b.advance(0.03)
    assert b.plant("w").cooling_factor == 1.5
    assert b.plant("w").events()[-1][0] == pytest.approx(0.06)


# -- smactl evaluate -------------------------------------------------------------------------


def test_evaluate_runs_a_grid_as_one_command(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "ev"
    code = main(
        [
            "evaluate",
            "--model",
            str(MODEL),
            "--presets",
            "flexinol_90c",
            "--seeds",
            "1,2",
            "--scenarios",
            "none,wave-load",
            "--duration",
            "12",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "evaluate.json").read_text())
    cells = doc["cells"]
    assert len(cells) == 4 and {(c["scenario"], c["seed"]) for c in cells} == {
        ("none", 1),
        ("none", 2),
        ("wave-load", 1),
        ("wave-load", 2),
    }
    for c in cells:
        d = out / "logs" / "flexinol_90c" / c["scenario"] / f"seed-{c['seed']}"
        for ctrl in ("anpmpc", "pid", "oracle"):
            rms = metrics_for_run(RunData.from_mcap(d / f"sine-0.05hz-disturbed--{ctrl}.mcap"))
            assert c[f"{ctrl}_rms"] == pytest.approx(rms["rms"], rel=1e-12)
        assert c["anpmpc_per_pid"] == pytest.approx(c["anpmpc_rms"] / c["pid_rms"])
        assert c["anpmpc_per_floor"] == pytest.approx(c["anpmpc_rms"] / c["oracle_rms"])
        assert c["pid_per_floor"] == pytest.approx(c["pid_rms"] / c["oracle_rms"])
        row = (
            f"| flexinol_90c | sine-0.05hz-disturbed | {c['scenario']} | {c['seed']} | "
            f"{c['anpmpc_rms']:.5f} | {c['pid_rms']:.5f} | {c['oracle_rms']:.5f} | "
            f"{c['anpmpc_per_pid']:.2f} | {c['anpmpc_per_floor']:.2f} | {c['pid_per_floor']:.2f} |"
        )
        assert row in text, row
    # The seed moved the wave-load's events, not the undisturbed ones.
    ev = {
        (c["scenario"], c["seed"]): json.loads(
            RunData.from_mcap(
                out
                / "logs"
                / "flexinol_90c"
                / c["scenario"]
                / f"seed-{c['seed']}"
                / "sine-0.05hz-disturbed--pid.mcap"
            ).attachments["scenario.json"]
        )["events"]
        for c in cells
    }
    assert ev[("none", 1)] == ev[("none", 2)] == {"cooling": [], "load": []}
    assert ev[("wave-load", 1)] != ev[("wave-load", 2)]
    summary = {s["scenario"]: s for s in doc["summary"]}
    r = [c["anpmpc_per_floor"] for c in cells if c["scenario"] == "wave-load"]
    assert summary["wave-load"]["anpmpc_per_floor_geomean"] == pytest.approx(math.sqrt(r[0] * r[1]))
    with (out / "evaluate.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and float(rows[0]["oracle_rms"]) == pytest.approx(cells[0]["oracle_rms"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenarios", "nope"], "scenario 'nope': neither a built-in one"),
        (["--seeds", "1,x"], "--seeds: 'x' is not a valid item"),
        (["--experiments", "open-loop-random"], "expected closed-loop ones"),
        (["--presets", "no_such_wire"], "neither a plant preset"),
        (["--seeds", "1,1"], "has duplicates"),
    ],
)
def test_evaluate_refuses_a_bad_grid(
    tmp_path: Path, capsys: pytest.CaptureFixture, args: list[str], message: str
) -> None:
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--model", str(MODEL), "--out", str(tmp_path / "x"), *args])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_plugin_backend_is_a_wire_of_sim_and_evaluate(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    rig = ["--backend-options", '{"seed": 3}']
    out = tmp_path / "ev"
    args = ["--model", str(MODEL), "--seeds", "1", "--scenarios", "wave-load", "--quiet"]
    grid = ["--backends", "scenario_rig:PlantRig", *rig, "--duration", "15", "--out", str(out)]
    assert main(["evaluate", *args, *grid]) == 0
    cells = json.loads((out / "evaluate.json").read_text())["cells"]
    assert [c["wire"] for c in cells] == ["flexinol_90c", "scenario_rig:PlantRig"]
    log = out / "logs" / "scenario_rig:PlantRig" / "wave-load" / "seed-1"
    run = RunData.from_mcap(log / "sine-0.05hz-disturbed--oracle.mcap")
    assert run.run_info["plant"] == "scenario_rig:PlantRig"
    scale = WireScale.of_diameter(load_default_model().thermal.diameter_m)
    want = scenarios.load("wave-load").realise(
        1, scale, round(15 / experiments.TS) * experiments.TS
    )
    assert json.loads(run.attachments["scenario.json"])["events"] == json.loads(
        json.dumps(want.to_json())
    )
    assert cells[1]["oracle_rms"] == pytest.approx(metrics_for_run(run)["rms"], rel=1e-12)
    capsys.readouterr()
    # `smactl sim` on it, with its floor on a fresh rig.
    sim = ["sim", "sine-0.05hz", "--model", str(MODEL), "--duration", "14", "--quiet"]
    assert (
        main(
            [
                *sim,
                "--backend",
                "scenario_rig:PlantRig",
                *rig,
                "--scenario",
                "wave-load",
                "--out",
                str(tmp_path / "s.mcap"),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if x.startswith("RMS error"))
    assert "n/a" not in line and len(line.split()) == 6
    with pytest.raises(SystemExit):
        main(["evaluate", "--backends", "scenario_rig:PlantRig", "--out", str(tmp_path / "y")])
    assert "give a model (--model)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*sim, "--backend", "no_such_module:Rig", "--out", str(tmp_path / "z.mcap")])
    assert "cannot import module 'no_such_module'" in capsys.readouterr().err
