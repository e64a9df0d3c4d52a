"""Identification (SPEC section 4): the protocol, the run on the simulated wire, the fit, the
MCAP recording, `fit_from_log`, and the `smactl identify` / `smactl fit` commands.

Thresholds, and why:
- fit residual per curve < 1e-3: the camera noise is 4e-4 RMS, so an adequate fit leaves about
  4e-4; the 1-2-1 network's shape error on the steepest curves adds some (measured: at most
  6.8e-4 over all presets). 2.5 x the noise catches a failed or wrong fit.
- open-loop RMS against `strain_true` on a fresh random-current run (5, 10 and 20 mA/s, 450 s)
  < 0.006: the thesis measured 0.0085 on its bench; measured here 0.0016-0.0043 over 5 seeds x
  4 presets x 13 and 7 levels (docs/identification.md). 0.006 still beats the thesis by 30 %.
- FOR curves start on the major curve they leave within 0.005 strain (12 % of the stroke): the
  wire keeps transforming for a moment after the estimated temperature turns (its true
  temperature lags the estimate, latent heat), measured at most 0.0037.
"""

from __future__ import annotations

import itertools
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader

from smactl import _core, record
from smactl import identify as idf
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.mcaplog import McapLogger, read_log, validate_log, validate_message
from smactl.model import load_model
from smactl.runlog import RunData

ACT = "wire"
OPEN_LOOP_RMS_MAX = 0.006
FIT_RMS_MAX = 1e-3
START_TOL = 0.005
#: What every identification state message has: the record's fields that are never missing,
#: and the measurements and the temperature estimate (identification has no controller, so
#: no prediction, setpoint or fault). The resistance is left out where no current flows.
STATE_KEYS = {f.name for f in record.fields("state") if not f.nullable} | {
    "current_a",
    "voltage_v",
    "strain",
    "temperature_c",
    "strain_true",
    "temperature_true_c",
}


def _backend(preset: str = "flexinol_90c", seed: int = 0) -> SimBackend:
    daq = SimBackend({ACT: PlantConfig(preset=preset, seed=seed)})
    daq.open([ACT])
    return daq


def _open_loop_rms(model: _core.Model, preset: str, lo: float, hi: float, seed: int) -> float:
    """A fresh wire (another noise seed), random currents at 5, 10 and 20 mA/s for 450 s."""
    u = idf.random_currents(450.0, 0.03, lo, hi, seed=seed)
    return idf.open_loop_run(model, _backend(preset, 1000 + seed), ACT, u, 0.03).rms()


@pytest.fixture(scope="module")
def full(tmp_path_factory: pytest.TempPathFactory) -> idf.Identification:
    """The thesis protocol on the default wire, recorded to MCAP (about 49 simulated min)."""
    log = tmp_path_factory.mktemp("identify") / "default_model.mcap"
    info = {"name": "sim", "preset": "flexinol_90c", "seed": 0, "hardware": False}
    return idf.identify(
        _backend(),
        ACT,
        idf.IdentifySettings(),
        idf.thermal_for_plant("flexinol_90c"),
        log_path=log,
        backend_info=info,
    )


# ---- the schedule -----------------------------------------------------------------------------


def test_default_schedule_is_the_thesis_protocol() -> None:
    s = idf.IdentifySettings()
    blocks = idf.protocol(s)
    fod = s.level_currents("fod")
    foa = s.level_currents("foa")
    assert len(fod) == len(foa) == 13
    assert fod[-1] == 0.5 and foa[0] == 0.15  # the major curves reverse at the range's ends
    assert np.all(np.diff(fod) > 0) and np.all(np.diff(foa) > 0)
    assert fod[0] > 0.15 and foa[-1] < 0.5  # no curve reverses at its own rest current
    u = np.concatenate([b.currents for b in blocks])
    assert u[-1] == 0.0
    assert np.all((u[:-1] >= 0.15 - 1e-12) & (u[:-1] <= 0.5 + 1e-12))
    curves_u = np.concatenate([b.currents for b in blocks if b.phase != "check"])
    assert np.max(np.abs(np.diff(curves_u[:-1]))) <= 0.005 * 0.03 * (1 + 1e-9)  # 5 mA/s ramps
    # The latent-heat check: after the last FOA curve's tail, before the end; ramps at 20 mA/s
    # through the CHECK_STEPS levels, from and back to i_max.
    names = [(b.curve, b.phase) for b in blocks]
    assert names[-2:] == [(None, "check"), (None, "end")] and names[-3] == ("foa", "tail")
    check = blocks[-2].currents
    assert check[-1] == 0.5 and np.max(np.abs(np.diff(np.r_[0.5, check]))) <= 0.02 * 0.03 + 1e-12
    held = [lv for lv in np.unique(np.round(check, 9)) if np.sum(np.isclose(check, lv)) >= 500]
    expected = sorted({round(0.15 + f * 0.35, 9) for f in idf.CHECK_STEPS})
    assert np.allclose(held, expected)
    # Logs from before the check had none: their settings read back without it.
    old = idf.IdentifySettings.from_mapping({"levels": 13})
    assert old.check_step_s == 0.0 and "check" not in {b.phase for b in idf.protocol(old)}
    assert math.isclose(s.duration_s(), len(u) * 0.03)
    assert 45 * 60 < s.duration_s() < 55 * 60
    curves = {(b.curve, b.index) for b in blocks if b.curve}
    assert len(curves) == 26
    for b in blocks:
        if b.phase == "reverse":
            rest = 0.15 if b.curve == "fod" else 0.5
            assert b.currents[-1] == pytest.approx(rest)


@given(
    i_min=st.floats(0.0, 1.0),
    span=st.floats(0.05, 1.0),
    levels=st.integers(2, 20),
    rate=st.floats(0.002, 0.05),
    dwell=st.sampled_from([0.0, 1.0, 5.0]),
    settle=st.floats(0.0, 20.0),
)
def test_schedule_properties(
    i_min: float, span: float, levels: int, rate: float, dwell: float, settle: float
) -> None:
    s = idf.IdentifySettings(
        i_min_a=i_min,
        i_max_a=i_min + span,
        levels=levels,
        rate_a_per_s=rate,
        dwell_s=dwell,
        settle_s=settle,
    )
    try:
        s.validate()
    except idf.IdentifyError as e:
        assert "rate_a_per_s" in str(e)  # only a ramp too fast for the spacing is refused here
        return
    blocks = idf.protocol(s)
    u = np.concatenate([b.currents for b in blocks])[:-1]
    assert np.all((u >= s.i_min_a - 1e-12) & (u <= s.i_max_a + 1e-12))
    # The curves ramp at `rate`, the latent-heat check at its own rate.
    fast = max(rate, idf.CHECK_RATE_A_PER_S)
    assert np.max(np.abs(np.diff(u))) <= fast * s.ts * (1 + 1e-9)
    curves_u = np.concatenate([b.currents for b in blocks if b.phase != "check"])[:-1]
    assert np.max(np.abs(np.diff(curves_u))) <= rate * s.ts * (1 + 1e-9)
    for kind in ("fod", "foa"):
        reversals = [b.level_a for b in blocks if b.curve == kind and b.phase == "reverse"]
        assert reversals == list(s.level_currents(kind))
        assert all(b > a for a, b in itertools.pairwise(reversals))


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("i_min_a", -0.1),
        ("i_max_a", 0.1),  # below i_min_a
        ("i_max_a", 7.0),  # above the 6.5 A absolute ceiling
        ("levels", 1),
        ("levels", 65),
        ("levels", 3.5),
        ("rate_a_per_s", 0.0),
        ("rate_a_per_s", 0.5),  # too fast for the level spacing
        ("dwell_s", -1.0),
        ("settle_s", float("nan")),
        ("ts", 0.0),
        ("starts", 0),
        ("rate_a_per_s", True),
    ],
)
def test_bad_settings_name_the_setting(field: str, value: object) -> None:
    s = idf.IdentifySettings(**{field: value})  # type: ignore[arg-type]
    with pytest.raises(idf.IdentifyError, match=rf"identify\.{field} = "):
        s.validate()
    with pytest.raises(idf.IdentifyError, match=rf"identify\.{field}"):
        idf.protocol(s)


def test_settings_from_mapping() -> None:
    s = idf.IdentifySettings.from_mapping({"levels": 7.0, "i_max_a": 0.45})
    assert s.levels == 7 and isinstance(s.levels, int) and s.i_max_a == 0.45
    with pytest.raises(idf.IdentifyError, match=r"unknown setting\(s\) \['level'\]"):
        idf.IdentifySettings.from_mapping({"level": 7})
    with pytest.raises(idf.IdentifyError, match=r"identify\.levels"):
        idf.IdentifySettings.from_mapping({"levels": 0})


# ---- temperature ------------------------------------------------------------------------------


def test_thermal_for_wire_scales_table_2_1() -> None:
    # Table 2.1, plus the alloy's latent heat (Dynalloy), which the table does not have.
    table = {**json.loads(_core.ThermalParams.thesis().to_json()), "latent_heat_j_per_g": 24.18}
    assert json.loads(idf.thermal_for_wire(0.254e-3, 0.1).to_json()) == table
    for preset in ("flexinol_90c", "flexinol_90c_plus10k", "flexinol_90c_thermal10"):
        assert json.loads(idf.thermal_for_plant(preset).to_json()) == table
    bare = idf.thermal_for_wire(0.254e-3, 0.1, latent_heat_j_per_g=0.0)
    assert bare.to_json() == _core.ThermalParams.thesis().to_json()
    thin = idf.thermal_for_plant("flexinol_90c_thin")
    plant = _core.Plant.preset_params("flexinol_90c_thin")
    # The same convection law as the plant's preset: h scales with d^(3n - 1).
    assert thin.h0 == pytest.approx(plant["h_ref_w_per_m2_k"], rel=1e-12)
    assert thin.mass_g == pytest.approx(0.03166 * (0.152 / 0.254) ** 2, rel=1e-12)
    assert thin.diameter_m == 0.152e-3
    with pytest.raises(idf.IdentifyError, match="plant preset 'nope'"):
        idf.thermal_for_plant("nope")
    with pytest.raises(idf.IdentifyError, match="h0"):
        idf.thermal_from_json('{"h0": -1}')
    with pytest.raises(idf.IdentifyError, match="unknown field `hh`"):
        idf.thermal_from_json('{"hh": 1}')


def test_temperature_and_prediction_are_the_controllers(full: idf.Identification) -> None:
    """Without latent heat the controller (open loop) estimates the same temperature and the
    offline NPM predicts the same strain, bit for bit, as identification's estimate and
    `npm_predict`."""
    doc = json.loads(full.model.to_json())
    doc["thermal"]["latent_heat_j_per_g"] = 0.0
    model = _core.Model.from_json(json.dumps(doc))
    ctl = _core.Controller(model.to_json(), idf.OPEN_LOOP_SETTINGS)
    ctl.mode = "open-loop"
    daq = _backend(seed=7)
    u = idf.random_currents(60.0, 0.03, 0.15, 0.5, seed=3)
    temps, preds, res = [], [], []
    for k in range(len(u)):
        a = daq.read().actuators[ACT]
        out = ctl.step(a.strain, math.nan, a.resistance_ohm, True, float(u[k]))
        assert out["command_a"] == u[k]
        temps.append(out["temperature_c"])
        preds.append(out["strain_pred_offline"])
        res.append(a.resistance_ohm)
        daq.command({ACT: out["command_a"]})
        daq.advance(0.03)
    mine = idf.estimate_temperatures(model.thermal, 0.03, np.r_[0.0, u[:-1]], res)
    assert np.array_equal(np.asarray(temps), mine)
    assert np.array_equal(np.asarray(preds), idf.npm_predict(model, mine))


def test_the_latent_heat_is_chosen_on_the_check(full: idf.Identification) -> None:
    """The default wire has latent heat: a candidate above 0 predicts the check best (16.1 of
    the tried 0 / 8.1 / 16.1 / 24.2 / 32.2 J/g); a wire without latent heat gets 0."""
    lh = json.loads(full.model.to_json())["provenance"]["latent_heat"]
    assert len(lh["candidates_j_per_g"]) == len(idf.LATENT_CANDIDATES) == len(lh["check_rms"])
    best = int(np.argmin(lh["check_rms"]))
    assert lh["chosen_j_per_g"] == lh["candidates_j_per_g"][best] > 0.0
    assert full.model.thermal.latent_heat_j_per_g == lh["chosen_j_per_g"]
    daq = SimBackend({ACT: PlantConfig(seed=3, params={"latent_heat_j_per_kg": 0.0})})
    daq.open([ACT])
    s = idf.IdentifySettings(levels=7)
    none = idf.identify(daq, ACT, s, idf.thermal_for_plant("flexinol_90c")).model
    lh = json.loads(none.to_json())["provenance"]["latent_heat"]
    assert lh["chosen_j_per_g"] == 0.0 and none.thermal.latent_heat_j_per_g == 0.0
    assert min(lh["check_rms"][1:]) > 1.3 * lh["check_rms"][0]  # measured: 1.7 x


def test_latent_heat_from_the_wire_and_from_the_model_agree(full: idf.Identification) -> None:
    """Identification takes the latent heat from the measured strain (there is no model yet),
    the controller from its model's: on the identification run itself, fed into a controller
    in open loop, the two estimates agree closer than the latent heat moves them (measured:
    RMS 1.03 K, max 4.3 K apart; the latent heat moves the heat-only estimate up to 5.2 K)."""
    d = full.data
    assert d.thermal.latent_heat_j_per_g > 0.0
    wire = idf.estimate_temperatures(d.thermal, 0.03, d.applied_a, d.resistance_ohm, d.strain)
    ctl = _core.Controller(full.model.to_json(), idf.OPEN_LOOP_SETTINGS)
    ctl.mode = "open-loop"
    own = np.empty(len(d.t))
    for k in range(len(d.t)):
        u = float(d.applied_a[k + 1]) if k + 1 < len(d.t) else 0.0
        own[k] = ctl.step(d.strain[k], math.nan, d.resistance_ohm[k], True, u)["temperature_c"]
    diff = own - wire
    assert float(np.sqrt(np.mean(diff**2))) < 1.5 and float(np.max(np.abs(diff))) < 6.0
    heat_only = idf.estimate_temperatures(d.thermal, 0.03, d.applied_a, d.resistance_ohm)
    assert float(np.max(np.abs(heat_only - wire))) > 4.0


# ---- the identified default wire --------------------------------------------------------------


def test_full_identification_gives_a_valid_model(full: idf.Identification) -> None:
    doc = json.loads(full.model.to_json())
    assert full.model.shape == (13, 13)
    assert doc["provenance"]["identify"] == idf.IdentifySettings().to_dict()
    # The wire's thermal parameters, with the latent heat the check chose.
    expected = json.loads(idf.thermal_for_plant("flexinol_90c").to_json())
    expected["latent_heat_j_per_g"] = doc["provenance"]["latent_heat"]["chosen_j_per_g"]
    assert doc["thermal"] == expected
    for kind in ("fod", "foa"):
        curves = doc[kind]["curves"]
        levels = [c["level_c"] for c in curves]
        assert all(b > a for a, b in itertools.pairwise(levels)), levels
        currents = [c["level_current_a"] for c in curves]
        assert currents == list(idf.IdentifySettings().level_currents(kind))
        for c in curves:
            assert c["rms"] < FIT_RMS_MAX, (kind, c)
            assert c["samples"] > 1000
    # Its text loads back as a model file (validated by the core).
    assert _core.Model.from_json(full.model.to_json()).shape == (13, 13)


def test_curves_leave_the_major_curves_and_the_major_curves_span_the_range(
    full: idf.Identification,
) -> None:
    doc = json.loads(full.model.to_json())
    v = _core.mlp_value
    asc = doc["foa"]["curves"][0]["weights"]  # FOA at the lowest level: major ascending
    desc = doc["fod"]["curves"][-1]["weights"]  # FOD at the highest level: major descending
    temps = idf.fit_temperatures(full.data, full.model.thermal)
    curves = {(c.kind, c.index): c for c in idf.extract_curves(full.data, temps)}
    for kind, major in (("fod", asc), ("foa", desc)):
        for i, c in enumerate(doc[kind]["curves"]):
            start = v(c["weights"], c["level_c"])
            assert abs(start - v(major, c["level_c"])) < START_TOL, (kind, i)
            data = curves[(kind, i)]
            t = data.temperature_c
            # Each curve starts at its temperature extremum and runs away from it.
            assert t[0] == (t.max() if kind == "fod" else t.min())
            assert data.level_c == c["level_c"]
    # The major curves cover the whole transformation (plant: 0.0448 cold, 0.0035 hot) and are
    # flat at both ends.
    for kind, w in (("foa", asc), ("fod", desc)):
        t = curves[(kind, 0 if kind == "foa" else 12)].temperature_c
        lo, hi = float(t.min()), float(t.max())
        assert lo < 40.0 and hi > 125.0
        assert v(w, lo) == pytest.approx(0.0448, abs=1e-3)
        assert v(w, hi) == pytest.approx(0.0035, abs=1e-3)
        for end in (lo, hi):
            # strain per K (measured up to 2.1e-5; the transformation is near 3e-3 per K)
            assert abs(_core.mlp_eval(w, end)[1]) < 5e-5


@pytest.mark.skipif(
    not (sys.platform == "linux" and platform.machine() == "x86_64"),
    reason="bit-for-bit reproduction is checked where the shipped file was made (libm differs)",
)
def test_the_shipped_default_model_is_this_identification(full: idf.Identification) -> None:
    """`benches/make_default_model.py` runs exactly this identification (the CLI, seed 0)."""
    assert idf.default_model_path().read_text() == full.model.to_json() + "\n"


def test_the_shipped_default_model_loads() -> None:
    model = idf.load_default_model()
    assert model.shape == (13, 13)
    prov = json.loads(model.to_json())["provenance"]
    assert prov["identify"] == idf.IdentifySettings().to_dict()
    assert prov["backend"]["preset"] == "flexinol_90c"
    rms = _open_loop_rms(model, "flexinol_90c", 0.15, 0.5, seed=4)
    assert rms < OPEN_LOOP_RMS_MAX, rms


def test_npm_reproduces_the_identification_run(full: idf.Identification) -> None:
    pred = idf.npm_predict(full.model, full.data.temperature_c)
    err = pred - full.data.strain_true
    rms = float(np.sqrt(np.mean(err**2)))
    assert rms < 0.003, rms  # measured 0.0016


def test_default_wire_predicts_a_fresh_random_run(full: idf.Identification) -> None:
    rms = _open_loop_rms(full.model, "flexinol_90c", 0.15, 0.5, seed=1)
    assert rms < OPEN_LOOP_RMS_MAX, rms


@pytest.mark.parametrize(
    ("preset", "lo", "hi"),
    [
        ("flexinol_90c_plus10k", 0.15, 0.5),
        ("flexinol_90c_thin", 0.1, 0.3),
        ("flexinol_90c_thermal10", 0.15, 0.5),
    ],
)
def test_other_wires(preset: str, lo: float, hi: float) -> None:
    """Seven levels per family (29 simulated minutes instead of 49; measured as accurate)."""
    s = idf.IdentifySettings(i_min_a=lo, i_max_a=hi, levels=7)
    res = idf.identify(_backend(preset), ACT, s, idf.thermal_for_plant(preset))
    assert res.model.shape == (7, 7)
    assert all(r["rms"] < FIT_RMS_MAX for r in idf.curve_table(res.model))
    rms = _open_loop_rms(res.model, preset, lo, hi, seed=2)
    assert rms < OPEN_LOOP_RMS_MAX, (preset, rms)


def test_fit_is_deterministic_whatever_the_threads(full: idf.Identification) -> None:
    one = idf.fit(full.data, {"log": full.log_path.name}, workers=1)  # type: ignore[union-attr]
    assert one.to_json() == full.model.to_json()


# ---- the log ----------------------------------------------------------------------------------


def test_fit_from_log_is_bit_identical(full: idf.Identification) -> None:
    assert full.log_path is not None
    refit = idf.fit_from_log(full.log_path)
    assert refit.to_json() == full.model.to_json()


def test_log_reads_back_with_the_mcap_library(full: idf.Identification) -> None:
    assert full.log_path is not None
    with open(full.log_path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        counts: dict[str, int] = {}
        first_state = None
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            if channel.topic == f"/sma/{ACT}/state" and first_state is None:
                first_state = json.loads(message.data)
    assert meta["run"]["experiment"] == "identification"
    assert meta["run"]["backend"] == "sim" and meta["run"]["actuator"] == ACT
    n = round(idf.IdentifySettings().duration_s() / 0.03)
    assert counts[f"/sma/{ACT}/state"] == n == len(full.data.t)
    assert counts[f"/sma/{ACT}/identify"] == len(full.data.markers)
    assert summary.statistics.message_count == sum(counts.values())
    doc = json.loads(attachments["identify.json"])
    assert doc["settings"] == idf.IdentifySettings().to_dict()
    assert doc["backend"] == {"name": "sim", "preset": "flexinol_90c", "seed": 0, "hardware": False}
    assert attachments["model.json"].decode() == full.model.to_json()
    assert first_state is not None and STATE_KEYS <= set(first_state)
    # Every key is in the log's schema: the record's state fields and identification's three.
    assert set(first_state) <= set(idf.STATE_SCHEMA["properties"])
    assert set(idf.STATE_SCHEMA["properties"]) - set(record.keys("state")) == {
        "k",
        "command_a",
        "applied_a",
    }
    validate_message(f"/sma/{ACT}/state", first_state, idf.STATE_SCHEMA)
    assert validate_log(full.log_path) == sum(counts.values())  # every message, strictly
    contents = read_log(full.log_path)
    assert contents.complete and not contents.topic("/events")  # nothing dropped
    for m in contents.topic(f"/sma/{ACT}/identify")[:5]:
        written = {k: v for k, v in m.items() if v is not None}  # read_log's None: left out
        validate_message(f"/sma/{ACT}/identify", written, idf.MARKER_SCHEMA)


def test_the_reports_curves_are_identifications_curves(full: idf.Identification) -> None:
    """smactl.experiments.report finds the curves by the `identify-KIND-I` modes and cuts them
    at the same turning point."""
    from smactl.experiments.report import for_curves_from_run
    from smactl.runlog import RunData

    assert full.log_path is not None
    theirs = for_curves_from_run(RunData.from_mcap(full.log_path), ACT)
    ours = idf.extract_curves(full.data, idf.fit_temperatures(full.data, full.model.thermal))
    assert [(c.kind, c.index) for c in theirs] == [(c.kind, c.index) for c in ours]
    for a, b in zip(theirs, ours, strict=True):
        assert np.array_equal(np.asarray(a.temperature_c), b.temperature_c)


def test_fit_from_the_demos_identification_log(tmp_path: Path) -> None:
    """`smactl demo` records `run_identification` through its own logger, without the
    identify.json attachment: the log is read with the defaults, checked against them, and
    refitted into the demo's model."""
    from smactl.experiments.demo import _identify

    model, log = _identify(tmp_path, PlantConfig(), 1, None)
    refit = json.loads(idf.fit_from_log(log).to_json())
    theirs = json.loads(model.to_json())
    for kind in ("fod", "foa"):
        assert refit[kind] == theirs[kind]
    assert refit["thermal"] == theirs["thermal"]


def test_cut_and_foreign_logs_are_refused(full: idf.Identification, tmp_path: Path) -> None:
    assert full.log_path is not None
    data = full.log_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(idf.IdentifyError, match=r"cut\.mcap: the run is incomplete: \d+ of"):
        idf.fit_from_log(cut)
    foreign = tmp_path / "other.mcap"
    with McapLogger(foreign, run={"backend": "sim", "experiment": "steps"}) as log:
        log.log(f"/sma/{ACT}/state", {"t": 0.0, "strain": 0.01})
    with pytest.raises(idf.IdentifyError, match=r"not an identification log .*run: steps"):
        idf.fit_from_log(foreign)
    with pytest.raises(idf.IdentifyError, match="cannot read log"):
        idf.fit_from_log(tmp_path / "missing.mcap")


def test_refit_with_other_thermal_parameters(full: idf.Identification) -> None:
    base = _core.ThermalParams.thesis()
    warmer = _core.ThermalParams(h0=base.h0 * 0.9)  # weaker convection: hotter estimates
    m = idf.fit(full.data, thermal=warmer)
    doc, ref = json.loads(m.to_json()), json.loads(full.model.to_json())
    assert doc["thermal"]["h0"] == pytest.approx(49.5)
    for kind in ("fod", "foa"):
        for a, b in zip(doc[kind]["curves"], ref[kind]["curves"], strict=True):
            assert a["level_c"] > b["level_c"]


def test_unknown_actuator_and_bad_settings_are_refused() -> None:
    daq = _backend()
    with pytest.raises(idf.IdentifyError, match=r"no actuator 'other' \(it has \['wire'\]\)"):
        idf.run_identification(daq, "other", idf.IdentifySettings(), _core.ThermalParams())
    with pytest.raises(idf.IdentifyError, match=r"identify\.levels"):
        idf.identify(daq, ACT, idf.IdentifySettings(levels=0), _core.ThermalParams())


# ---- hardware pacing --------------------------------------------------------------------------


def test_hardware_backend_is_paced_on_absolute_deadlines() -> None:
    # No latent-heat check (its steps last 130 s): pacing is the same on a short schedule.
    s = idf.IdentifySettings(
        i_min_a=0.15,
        i_max_a=0.2,
        levels=2,
        rate_a_per_s=0.5,
        settle_s=0.1,
        ts=0.01,
        check_step_s=0.0,
    )
    assert 1.0 < s.duration_s() < 3.0
    daq = SimBackend({ACT: PlantConfig(seed=1)}, realtime=True)
    daq.open([ACT])
    assert daq.hardware
    start = time.monotonic()
    data = idf.run_identification(daq, ACT, s, _core.ThermalParams.thesis())
    wall = time.monotonic() - start
    n = len(data.t)
    assert n == round(s.duration_s() / s.ts)
    # Absolute deadlines: the run takes its duration (the last period starts at (n-1) ts),
    # whatever the per-period work, and the sample times follow the wall clock.
    assert (n - 1) * s.ts <= wall < n * s.ts + 0.5, (wall, n)
    assert data.overruns < n // 5
    assert data.t[-1] == pytest.approx((n - 1) * s.ts, abs=0.2)
    assert np.all(np.diff(data.t) >= 0)
    daq.close()


# ---- the commands -----------------------------------------------------------------------------


def _smactl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "smactl.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


SHORT = ("--levels", "3", "--settle", "5")


def test_cli_identify_then_fit(tmp_path: Path) -> None:
    r = _smactl("identify", *SHORT, "--seed", "4", "--out", "m.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "identify wire" in r.stderr  # the progress bar
    assert "FOD 2" in r.stdout and "log: m.mcap" in r.stdout
    model = load_model(tmp_path / "m.json")
    assert model.shape == (3, 3)
    prov = json.loads(model.to_json())["provenance"]
    backend = {"name": "sim", "preset": "flexinol_90c", "seed": 4, "hardware": False}
    assert prov["backend"] == backend
    assert prov["log"] == "m.mcap"
    r = _smactl("fit", "m.mcap", "--out", "again.json", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "again.json").read_bytes() == (tmp_path / "m.json").read_bytes()
    # Existing outputs are kept unless --force.
    r = _smactl("identify", *SHORT, "--out", "m.json", cwd=tmp_path)
    assert r.returncode == 2 and "m.json exists" in r.stderr
    r = _smactl("fit", "m.mcap", "--out", "again.json", cwd=tmp_path)
    assert r.returncode == 2 and "again.json exists" in r.stderr


def test_cli_identify_from_a_config(tmp_path: Path) -> None:
    (tmp_path / "rig.toml").write_text(
        '[daemon]\nperiod_s = 0.03\n[daq]\nbackend = "sim"\n'
        '[daq.options.plants.w1]\npreset = "flexinol_90c_thin"\nseed = 2\n'
        '[[actuator]]\nname = "w1"\nu_min_a = 0.1\nu_max_a = 0.3\n'
    )
    r = _smactl(
        "identify", "--config", "rig.toml", *SHORT, "--out", "w1.json", "--quiet", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    model = load_model(tmp_path / "w1.json")
    doc = json.loads(model.to_json())
    assert doc["thermal"]["diameter_m"] == 0.152e-3  # the plant's geometry
    assert doc["provenance"]["identify"]["i_min_a"] == 0.1  # the actuator's limits
    assert doc["provenance"]["actuator"] == "w1"
    # The check chose among multiples of Flexinol's latent heat.
    chosen = doc["thermal"]["latent_heat_j_per_g"]
    tried = doc["provenance"]["latent_heat"]["candidates_j_per_g"]
    assert chosen in tried and max(tried) == pytest.approx(idf.FLEXINOL_LATENT_HEAT_J_PER_G * 4 / 3)
    r = _smactl(
        "identify",
        "--config",
        "rig.toml",
        *SHORT,
        "--latent-heat",
        "0",
        "--out",
        "w0.json",
        "--quiet",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert (
        json.loads(load_model(tmp_path / "w0.json").to_json())["thermal"]["latent_heat_j_per_g"]
        == 0.0
    )
    contents = read_log(tmp_path / "w1.mcap")
    assert b'preset = "flexinol_90c_thin"' in contents.attachments["config.toml"]
    r = _smactl(
        "identify", "--config", "rig.toml", "--i-max", "0.4", "--out", "x.json", cwd=tmp_path
    )
    assert r.returncode == 2
    assert "--i-max 0.4 A is outside the actuator's configured current range" in r.stderr


def test_cli_identify_a_wire_from_a_file_then_control_it(tmp_path: Path) -> None:
    """A wire that is not a preset: its geometry gives the thermal model and the current
    range, the provenance records what differs from the preset, and `smactl sim` on the same
    file keeps the controller inside the range the model was identified over."""
    (tmp_path / "wire.toml").write_text("preset = 'flexinol_90c'\n[params]\ndiameter_m = 0.2e-3\n")
    r = _smactl(
        "identify",
        *SHORT,
        "--plant",
        "wire.toml",
        "--seed",
        "4",
        "--out",
        "m.json",
        "--quiet",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(load_model(tmp_path / "m.json").to_json())
    assert doc["provenance"]["backend"] == {
        "name": "sim",
        "preset": "flexinol_90c",
        "params": {"diameter_m": 0.2e-3},
        "seed": 4,
        "hardware": False,
    }
    assert doc["thermal"]["diameter_m"] == 0.2e-3
    lo, hi = idf.current_range(idf.thermal_for_wire(0.2e-3, 0.1))
    assert (doc["provenance"]["identify"]["i_min_a"], doc["provenance"]["identify"]["i_max_a"]) == (
        lo,
        hi,
    )
    assert 0.1 < lo < 0.15 and 0.3 < hi < 0.5  # a thinner wire than Table 2.1's, less current
    r = _smactl(
        "sim",
        "sine-0.05hz",
        "--model",
        "m.json",
        "--plant",
        "wire.toml",
        "--quiet",
        "--out",
        "s.mcap",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    a = RunData.from_mcap(tmp_path / "s.mcap").actuator()
    u = a.control["command_a"]
    assert u.min() >= lo - 1e-12 and u.max() <= hi + 1e-12
    assert u.max() > 0.9 * hi  # the range is used, not just respected
    assert "diameter_m=0.0002" in RunData.from_mcap(tmp_path / "s.mcap").run_info["plant"]


def test_current_range_carries_the_thesis_range_to_other_wires() -> None:
    """Table 2.1's wire gets the thesis's 150-500 mA; another wire the currents at which its
    thermal model settles at the same temperatures, whatever its length."""
    ref = _core.ThermalParams.thesis()
    assert idf.current_range(ref) == idf.THESIS_RANGE_A
    assert idf.current_range(idf.thermal_for_wire(0.254e-3, 0.1)) == idf.THESIS_RANGE_A
    for d, length in ((0.152e-3, 0.1), (0.38e-3, 0.05), (0.1e-3, 0.2)):
        th = idf.thermal_for_wire(d, length)
        lo, hi = idf.current_range(th)
        for i, i_ref in ((lo, 0.15), (hi, 0.5)):
            t_ref = ref.steady_state(i_ref, ref.resistance_ohm)
            # Rounded to the mA: within half a mA of the exact current, so within its slope.
            slope = (
                th.steady_state(i + 1e-4, th.resistance_ohm) - th.steady_state(i, th.resistance_ohm)
            ) / 1e-4
            assert abs(th.steady_state(i, th.resistance_ohm) - t_ref) <= 0.5e-3 * slope + 1e-9
        scale = (d / 0.254e-3) ** (1 + 1.5 * 0.148)
        assert lo == pytest.approx(0.15 * scale, abs=1e-3) and hi == pytest.approx(
            0.5 * scale, abs=1e-3
        )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--levels", "1"), "identify.levels = 1: must be between 2 and 64"),
        (("--rate", "-0.005"), "identify.rate_a_per_s = -0.005"),
        (("--i-min", "0.6"), "identify.i_max_a = 0.5: must be greater than i_min_a (0.6)"),
        (("--settle", "1e9"), "identify.settle_s"),
        (("--plant", "nope"), "--plant 'nope': neither a plant preset (flexinol_90c, "),
        (("--preset", "nope"), "--plant 'nope': neither a plant preset"),
        (("--backend", "can", "--plant", "flexinol_90c"), "--plant applies to the sim backend"),
        (("--thermal", "missing.json"), "--thermal missing.json: cannot read"),
        (("--latent-heat", "-1"), "latent_heat_j_per_g must be finite and >= 0, got -1"),
        (("--config", "missing.toml"), "missing.toml"),
    ],
)
def test_cli_errors_are_one_line_naming_the_setting(
    args: tuple[str, ...], message: str, tmp_path: Path
) -> None:
    r = _smactl("identify", *args, "--out", "m.json", cwd=tmp_path)
    assert r.returncode == 2, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smactl: error: "), r.stderr
    assert message in lines[0]
    assert not (tmp_path / "m.json").exists() and not (tmp_path / "m.mcap").exists()


def test_cli_fit_errors(tmp_path: Path) -> None:
    (tmp_path / "junk.mcap").write_bytes(b"not mcap at all")
    r = _smactl("fit", "junk.mcap", "--out", "m.json", cwd=tmp_path)
    assert r.returncode == 2
    # Not an identification log, so read as a record: the reader says what the file is not.
    assert r.stderr.strip() == (
        "smactl: error: junk.mcap: not an MCAP file (starts with b'not mcap', expected "
        "b'\\x89MCAP0\\r\\n', 15 bytes)"
    )
