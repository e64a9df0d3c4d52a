"""Identification from the data a bench really has (issue 18, musts 3, 4 and 7): the bench
fixtures (the project's plant, a 0.1 mm x 15 cm wire on the PWM duty of 6 V, logged as CSV at
two rates) imported, fitted from a major loop and three steps, the held-out random record
predicted, and the fitted model closing the loop on the same PWM-driven wire; the parts of the
fit on their own (the derived curves, tied levels, the refusals, the non-monotone option, the
thermal time constant from the strain, the thermal parameters from a measured temperature, the
latent-heat stall)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl import _core
from smactl.cli import main
from smactl.config.models import builtin_model_path
from smactl.experiments.report import metrics_for_run
from smactl.model.files import parse_model
from smactl.model.identify import IdentifyError, thermal_for_wire
from smactl.model.identify.fromrecords import (
    RecordsFitSettings,
    derived_weights,
    fit_records,
    time_constant_s,
)
from smactl.model.identify.records import Recording, read_recordings
from smactl.model.identify.thermalfit import estimate_stall, fit_thermal
from smactl.runlog import RunData

BENCH = Path(__file__).parent / "data" / "bench"
sys.path.insert(0, str(BENCH))
import make_bench_fixtures as fx  # noqa: E402

WIRE = ["--wire", str(fx.DIAMETER_M), str(fx.LENGTH_M)]
FIT = ("major_loop", "step_1", "step_2", "step_3")


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("imported")
    assert main(["import", str(BENCH / "bench_csv.toml"), "--out", str(out)]) == 0
    return out


def _fit(tmp: Path, logs: list[Path], *extra: str, capsys: Any) -> dict[str, Any]:
    capsys.readouterr()
    model = tmp / "model.json"
    args = ["fit", *map(str, logs), "--out", str(model), *WIRE, "--json", "--force", *extra]
    assert main(args) == 0
    return {"report": json.loads(capsys.readouterr().out), "model": model}


@pytest.fixture(scope="module")
def fitted(imported: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """`smactl fit` on every imported record (the held-out one is left out by the fit)."""
    model = tmp_path_factory.mktemp("fit") / "bench.json"
    args = ["fit", *map(str, sorted(imported.glob("*.mcap"))), "--out", str(model), *WIRE]
    assert main([*args, "--quiet"]) == 0
    return {"model": model, "doc": json.loads(model.read_text())}


def _predict(model: Path, log: Path, tmp: Path) -> dict[str, Any]:
    out = tmp / f"{log.stem}.json"
    args = ["predict", str(model), str(log), "--out", str(tmp / f"{log.stem}.p.mcap")]
    assert main([*args, "--no-plot", "--force", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_the_fixtures_fit_from_a_major_loop_and_three_steps(fitted: dict[str, Any]) -> None:
    doc = fitted["doc"]
    prov = doc["provenance"]
    assert prov["records"] == list(FIT) and prov["held_out"] == ["random_duty"]
    assert doc["thermal"]["input"] == {"kind": "pwm", "supply_v": 6.0, "unit": "duty"}
    form = prov["form"]
    # No heating branch but the one from rest: the FOA family is derived; the steps and the
    # major loop's cooling are measured FOD curves.
    assert form["foa"]["measured"] == 1 and form["foa"]["derived"] >= 8, form
    assert form["fod"]["measured"] >= 4, form
    for kind in ("foa", "fod"):
        rules = [c.get("rule") for c in doc[kind]["curves"]]
        assert rules.count("scaled_major") == form[kind]["derived"]
        levels = [c["level_c"] for c in doc[kind]["curves"]]
        assert levels == sorted(levels) and len(set(levels)) == len(levels)
    # From the strain alone: the time constant (the mass moved), the gain kept.
    tf = prov["thermal_fit"]
    assert tf["identified"].startswith("the thermal time constant")
    prior = thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0)
    assert doc["thermal"]["h0"] == prior.h0 and doc["thermal"]["mass_g"] != prior.mass_g
    assert (
        min(tf["sensitivity"]["time_constant_x0.9"], tf["sensitivity"]["time_constant_x1.1"]) > 1.05
    )
    # Close to the plant's own (its mass over the (2.38) fit of its convection and radiation):
    # 1.75 s; 1.92 s was fitted (the prior, Table 2.1 scaled to the wire, says 1.41 s).
    assert tf["time_constant_s"] == pytest.approx(_plant_time_constant(), rel=0.15)


def test_the_held_out_record_and_every_record_are_predicted(
    fitted: dict[str, Any], imported: Path, tmp_path: Path
) -> None:
    held = _predict(fitted["model"], imported / "random_duty.mcap", tmp_path)
    # 3.97e-3 seen (the full reversal-curve protocol's model: 1.43e-2, benches/byo_bench.py).
    assert held["open_loop"]["rms"] < 5e-3, held
    for log in sorted(imported.glob("*.mcap")):
        f = _predict(fitted["model"], log, tmp_path)
        ratio = f["one_step"]["rms"] / f["persistence"]["rms"]
        assert ratio <= 0.7, (log.stem, ratio)  # 0.13-0.26 seen; step_2 has a 0.2 s dropout


def test_the_fitted_model_closes_the_loop_on_the_pwm_wire(
    fitted: dict[str, Any], tmp_path: Path
) -> None:
    plant = tmp_path / "wire.toml"
    params = "\n".join(f"{k} = {v!r}" for k, v in fx.plant_params().items())
    plant.write_text(
        f'preset = "flexinol_90c"\ninput = "pwm"\nsupply_v = {fx.SUPPLY_V}\n[params]\n{params}\n'
    )
    out = tmp_path / "steps.mcap"
    sim = ["sim", "steps", "--model", str(fitted["model"]), "--plant", str(plant), "--quiet"]
    assert main([*sim, "--duration", "300", "--out", str(out)]) == 0
    run = RunData.from_mcap(out)
    a = run.actuator()
    assert set(a.state["fault"]) == {"none"}
    duty = a.control["command_a"]
    assert np.nanmin(duty) >= 0.0 and np.nanmax(duty) <= 0.3 + 1e-9  # the fitted input range
    f = metrics_for_run(run)
    assert f["settled_rms"] < 1e-3, f  # 1.5e-4 seen


def test_a_major_loop_alone_gives_inner_curves_that_close_on_the_major_loop(
    imported: Path, tmp_path: Path, capsys: Any
) -> None:
    got = _fit(tmp_path, [imported / "major_loop.mcap"], capsys=capsys)
    rep, doc = got["report"], json.loads(got["model"].read_text())
    assert rep["form"]["foa"]["measured"] == 1 and rep["form"]["fod"]["measured"] == 1
    assert doc["provenance"]["form"]["fod"]["form"] == "derived"
    model = parse_model(got["model"].read_text())
    cold = doc["foa"]["curves"][0]["level_c"]
    major = doc["fod"]["curves"][-1]["weights"]
    npm = model.npm(cold)
    closed = 0
    for c in doc["fod"]["curves"][:-1]:
        assert c["rule"] == "scaled_major"
        b = c["weights"][4] / major[4]  # the rule's scale of the major descending network
        npm.reset(cold)
        rest, top, end = npm.run([cold, c["level_c"], cold])  # up the major branch, back
        assert min(rest, top) - 1e-12 <= end <= max(rest, top) + 1e-12  # between the two
        if 0.0 < b < 1.0:  # not clipped: back exactly at the rest the loop started from
            assert end == pytest.approx(rest, abs=1e-9), c["level_c"]
            closed += 1
    assert closed >= 4, closed


@settings(max_examples=100, deadline=None)
@given(
    w=st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7),
    v=st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7),
    frac=st.floats(0.0, 1.0),
    kind=st.sampled_from(["foa", "fod"]),
)
def test_the_scaled_major_rule_scales_the_major_network(
    w: list[float], v: list[float], frac: float, kind: str
) -> None:
    cold, hot = 20.0, 140.0
    asc = [w[0] / 30, w[1] / 30, w[2], w[3], w[4] * 0.02, w[5] * 0.02, w[6] * 0.02]
    desc = [v[0] / 30, v[1] / 30, v[2], v[3], v[4] * 0.02, v[5] * 0.02, v[6] * 0.02]
    level = cold + frac * (hot - cold)
    got = derived_weights(kind, level, asc, desc, cold, hot)
    base = asc if kind == "foa" else desc
    assert got[:4] == base[:4] and got[6] == base[6]
    scale = [g / b for g, b in zip(got[4:6], base[4:6], strict=True) if b != 0]
    assert all(0.0 <= s <= 1.0 for s in scale), scale
    assert len(set(scale)) <= 1 or math.isclose(scale[0], scale[1], rel_tol=1e-12)


def test_tied_levels_are_pooled_into_one_curve(imported: Path, tmp_path: Path, capsys) -> None:
    logs = [imported / f"{n}.mcap" for n in FIT]
    rep = _fit(tmp_path, logs, "--keep-thermal", capsys=capsys)["report"]
    rest = [b for b in rep["branches"] if b["kind"] == "foa"]
    # Every record heats from ambient: one major ascending curve from all four.
    assert len(rest) == 1 and rest[0]["major"] and sorted(rest[0]["records"]) == sorted(FIT)
    assert rep["thermal_fit"]["identified"].startswith("nothing")


def test_what_the_data_cannot_give_is_refused_by_name(imported: Path, tmp_path: Path) -> None:
    recs = read_recordings([imported / "major_loop.mcap"])
    r = recs[0]
    half = len(r) // 2  # heated to the top, never cooled
    cut = Recording(**{**r.__dict__, **{k: getattr(r, k)[:half] for k in _ARRAYS}})
    th = thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0).with_input("pwm", fx.SUPPLY_V)
    with pytest.raises(IdentifyError, match="major descending"):
        fit_records([cut], th, RecordsFitSettings(time_constant=False))
    flipped = Recording(**{**r.__dict__, "strain": -r.strain})  # the mapping's sign wrong
    fit = fit_records([flipped], th, RecordsFitSettings(time_constant=False, starts=1))
    assert fit.direction == 1.0 and fit.model.to_json()  # fitted, and said (the CLI's note)
    held = Recording(**{**r.__dict__, "held_out": True})
    with pytest.raises(IdentifyError, match="every record is held out"):
        fit_records([held], th)
    with pytest.raises(IdentifyError, match="driven by"):
        fit_records(recs, thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0))
    with pytest.raises(SystemExit):
        main(["fit", str(imported / "major_loop.mcap"), "--out", str(tmp_path / "m.json")])


_ARRAYS = ("t", "applied", "strain", "resistance_ohm", "temperature_c")


def test_the_shape_follows_the_data_when_asked(imported: Path, tmp_path: Path, capsys) -> None:
    logs = [imported / f"{n}.mcap" for n in FIT]
    mono = _fit(tmp_path, logs, "--keep-thermal", capsys=capsys)
    a = json.loads(mono["model"].read_text())
    free = _fit(tmp_path, logs, "--keep-thermal", "--shape", "free", capsys=capsys)
    b = json.loads(free["model"].read_text())
    # The monotone shape flattens the heating branch's dip; it says by how much.
    res = mono["report"]["shape_residual"]
    assert max(v["rms"] for v in res.values()) > 1e-4, res
    assert a["foa"]["curves"][0]["weights"] != b["foa"]["curves"][0]["weights"]
    assert b["provenance"]["settings"]["shape"] == "free"


def _plant_time_constant() -> float:
    """The fixture wire's thermal time constant at ambient: its mass and specific heat over
    the (2.38) fit h0 + h2 T^2 of its convection (Morgan's law) and radiation, 25-140 C."""
    p = {**_core.Plant.preset_params("flexinol_90c"), **fx.plant_params()}
    h0, h2 = _plant_h()
    mass_g = _plant_mass_g()
    h = h0 + h2 * p["ambient_c"] ** 2
    cp = p["cp_j_per_kg_k"] / 1000
    return mass_g * cp / (h * math.pi * p["diameter_m"] * p["length_m"])


def _plant_mass_g() -> float:
    p = {**_core.Plant.preset_params("flexinol_90c"), **fx.plant_params()}
    return p["density_kg_m3"] * math.pi * p["diameter_m"] ** 2 / 4 * p["length_m"] * 1e3


def _plant_h() -> tuple[float, float]:
    p = {**_core.Plant.preset_params("flexinol_90c"), **fx.plant_params()}
    ta = p["ambient_c"]
    t = np.linspace(25.0, 140.0, 200)
    dt = t - ta
    h = p["h_ref_w_per_m2_k"] * (dt / p["h_dt_ref_k"]) ** p["h_exponent"]
    h += p["emissivity"] * 5.670374419e-8 * ((t + 273.15) ** 4 - (ta + 273.15) ** 4) / dt
    c = np.linalg.lstsq(np.c_[np.ones_like(t), t**2], h, rcond=None)[0]
    return float(c[0]), float(c[1])


def _plant_records(ts: float = 0.03) -> list[Recording]:
    """The fixtures' records run again on the plant with a thermocouple and V/I logged (its
    true temperature and resistance), per control period."""
    rng = np.random.default_rng(3)
    out = []
    for name in ("major_loop", "step_1", "step_2", "step_3", "random_duty"):
        duty = fx.duty_profile(name, rng)
        per = round(ts / fx.DUTY_DT_S)
        d = duty[: duty.size // per * per].reshape(-1, per).mean(axis=1)
        plant = _core.Plant(params=fx.plant_params(), seed=1)
        rows = [plant.step(float(u), ts, "pwm", fx.SUPPLY_V) for u in d]
        col = {k: np.array([r[k] for r in rows]) for k in rows[0] if k != "t"}
        out.append(
            Recording(
                name,
                name,
                ts,
                "pwm",
                fx.SUPPLY_V,
                False,
                np.arange(d.size) * ts,
                d,
                col["strain_true"],
                col["resistance_true_ohm"],
                col["temperature_true_c"],
            )
        )
    return out


def test_the_thermal_model_is_fitted_to_a_measured_temperature() -> None:
    prior = thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0).with_input("pwm", fx.SUPPLY_V)
    recs = _plant_records()
    th, rep = fit_thermal(recs, prior)
    h0, _ = _plant_h()
    # 0.00797 g against 0.00760 g, h0 74.3 against 76.6 W/m^2K seen.
    assert th.mass_g == pytest.approx(_plant_mass_g(), rel=0.10), rep
    assert th.h0 == pytest.approx(h0, rel=0.10), rep
    assert th.latent_heat_j_per_g > 5.0  # the plant's is 24.18 J/g (18.5 fitted)
    assert rep["rms_k"] < 5.0 and set(rep["sensitivity"]) >= {"h0_x1.1", "mass_g_x1.1"}
    fit = fit_records(recs, prior, RecordsFitSettings(starts=2))
    assert fit.thermal_fit["identified"].startswith("h0, h2, the thermal mass")
    assert fit.model.thermal.mass_g == th.mass_g
    assert time_constant_s(th) == pytest.approx(_plant_time_constant(), rel=0.10)


def _stalling_model() -> _core.Model:
    """The built-in model with its FOA levels squeezed below its transformation and the
    latent heat of Flexinol: its major-loop span is almost nothing (issue 18's item 5)."""
    doc = json.loads(builtin_model_path().read_text())
    curves = doc["foa"]["curves"]
    for i, c in enumerate(curves):
        c["level_c"] = 30.0 + 0.1 * i
    doc["thermal"]["latent_heat_j_per_g"] = 24.18
    return parse_model(json.dumps(doc))


def test_an_estimate_that_cannot_move_is_found() -> None:
    ok = json.loads(builtin_model_path().read_text())
    ok["thermal"]["latent_heat_j_per_g"] = 24.18
    assert estimate_stall(parse_model(json.dumps(ok)), 0.5) is None
    why = estimate_stall(_stalling_model(), 0.5)
    assert why is not None and "stalls" in why and "latent heat" in why, why


def test_the_daemon_says_so_when_it_loads_such_a_model(tmp_path: Path) -> None:
    from smactl.config.load import validate_config
    from smactl.loop.daemon.prepare import prepare

    model = tmp_path / "stall.json"
    model.write_text(_stalling_model().to_json())
    cfg = validate_config(
        {"daq": {"backend": "sim"}, "actuator": [{"name": "w", "model": str(model)}]}
    )
    (p,) = prepare(cfg)
    assert len(p.warnings) == 1 and "stalls" in p.warnings[0]
    default = validate_config({"daq": {"backend": "sim"}, "actuator": [{"name": "w"}]})
    assert prepare(default)[0].warnings == ()


def _steps_record(name: str, levels: list[float], ts: float = 0.03) -> Recording:
    """The fixture wire driven from rest up to each duty of `levels` for 1.5 s (the heating
    cut short: partial curves) and back to rest for 6 s, measured strain only."""
    up, down = round(1.5 / ts), round(6.0 / ts)
    duty = np.concatenate([np.r_[np.full(up, d), np.zeros(down)] for d in levels])
    plant = _core.Plant(params=fx.plant_params(), seed=1)
    y = np.array([plant.step(float(u), ts, "pwm", fx.SUPPLY_V)["strain_true"] for u in duty])
    n = duty.size
    nan = np.full(n, math.nan)
    return Recording(
        name, name, ts, "pwm", fx.SUPPLY_V, False, np.arange(n) * ts, duty, y, nan, nan.copy()
    )


def test_partial_and_repeated_reversal_curves_are_fitted_as_curves() -> None:
    recs = [_steps_record("a", [0.3, 0.22, 0.26]), _steps_record("b", [0.26, 0.3, 0.22])]
    th = thermal_for_wire(fx.DIAMETER_M, fx.LENGTH_M, 0.0).with_input("pwm", fx.SUPPLY_V)
    fit = fit_records(recs, th, RecordsFitSettings(time_constant=False, starts=2))
    fod = [b for b in fit.branches if b.kind == "fod"]
    # Three step heights, each run twice: three FOD curves, each pooled from both records, at
    # the duty that heated it.
    assert len(fod) == 3 and all(sorted(b.records) == ["a", "b"] for b in fod), fod
    assert sorted(round(b.level_input, 6) for b in fod) == [0.22, 0.26, 0.3]
    assert fit.form["fod"]["measured"] == 3
    assert max(fit.open_loop_rms.values()) < 2e-3, fit.open_loop_rms


def _sagging_supply_csv(folder: Path) -> Path:
    """A random-duty record of the fixture wire on a supply that sags under load (6 V idle,
    `Vs = 6 (1 - 0.6 D)`), logged every 10 ms with the supply, and its mapping (with and
    without the `[supply]` channel)."""
    rng = np.random.default_rng(7)
    dt = 0.01
    duty = np.zeros(round(16.0 / dt))
    k = round(1.0 / dt)
    while k < duty.size:
        hold = round(rng.uniform(0.3, 1.5) / dt)
        duty[k : k + hold] = rng.uniform(0.0, 0.3)
        k += hold
    supply = fx.SUPPLY_V * (1.0 - 0.6 * duty)
    plant = _core.Plant(params=fx.plant_params(), seed=1)
    strain = [
        plant.step(float(d), dt, "pwm", float(v))["strain_true"]
        for d, v in zip(duty, supply, strict=True)
    ]
    # Sample k is the wire after step k: the position logger's stamp is (k + 1) dt.
    rows = [
        f"{k * dt:.3f},{d:.4f},{v:.4f},{(0.012 - fx.LENGTH_M * y) * 1e3:.5f}"
        for k, (d, v, y) in enumerate(zip(duty, supply, strain, strict=True))
    ]
    (folder / "sag.csv").write_text("t_s,duty,supply_v,position_mm\n" + "\n".join(rows) + "\n")
    base = (
        'period_s = 0.03\nactuator = "wire"\nfile = "sag.csv"\n[time]\ncolumn = "t_s"\n'
        '[input]\ncolumn = "duty"\nkind = "pwm"\nunit = "fraction"\nsupply_v = 6.0\n'
        '[output]\ncolumn = "position_mm"\nquantity = "position"\nunit = "mm"\nsign = -1\n'
        'gauge_length_m = 0.15\nzero = "first"\nzero_strain = 0.0447\n'
        '[[record]]\nname = "sag"\n'
    )
    (folder / "plain.toml").write_text(base)
    (folder / "supply.toml").write_text(base + '[record.supply]\ncolumn = "supply_v"\n')
    return folder


def test_a_logged_supply_corrects_each_periods_power(
    fitted: dict[str, Any], tmp_path: Path
) -> None:
    folder = _sagging_supply_csv(tmp_path)
    rms = {}
    for name in ("plain", "supply"):
        out = tmp_path / name
        assert main(["import", str(folder / f"{name}.toml"), "--out", str(out)]) == 0
        state = RunData.from_mcap(out / "sag.mcap").actuator().state
        logged = state.get("supply_v")
        assert (logged is not None and bool(np.any(np.isfinite(logged)))) == (name == "supply")
        rms[name] = _predict(fitted["model"], out / "sag.mcap", tmp_path)["open_loop"]["rms"]
    # The model knows a 6 V supply; the sag takes up to 18 % of it (a third of the power).
    assert rms["supply"] < 0.5 * rms["plain"], rms
    recs = read_recordings([tmp_path / "supply" / "sag.mcap"])
    duty = RunData.from_mcap(tmp_path / "supply" / "sag.mcap").actuator().state["input_applied"]
    ok = np.isfinite(duty) & (duty > 0)
    assert np.all(recs[0].applied[ok] < duty[ok])  # the same power on 6 V: a smaller duty


def test_a_supply_channel_is_for_a_pwm_input_only(tmp_path: Path, capsys: Any) -> None:
    folder = _sagging_supply_csv(tmp_path)
    text = (folder / "supply.toml").read_text().replace('kind = "pwm"', 'kind = "voltage"')
    text = text.replace('unit = "fraction"\nsupply_v = 6.0', 'unit = "V"')
    (folder / "bad.toml").write_text(text)
    with pytest.raises(SystemExit):
        main(["import", str(folder / "bad.toml"), "--out", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert "record[0].supply" in err and "a supply is for a pwm input, not voltage" in err, err
