"""Input kinds end to end: a 0.5 mm x 1 m wire switched by PWM from a 12 V supply (not the
default wire, not the default driver) in closed loop through `smactl sim` and through the CAN
emulator's duty signal, and the config keys that set an actuator's input and its limits."""

from __future__ import annotations

import json
import math
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon_helpers import DaemonProc, make_config
from daemon_logs import only_log, validate_all
from smactl import _core
from smactl.cli import main
from smactl.config.load import validate_config
from smactl.config.models import builtin_model_path
from smactl.config.problems import ConfigError
from smactl.daq.can import CanBackend
from smactl.daq.emulator import DeviceEmulator, WireParams
from smactl.experiments.report import metrics_for_run
from smactl.loop.daemon.prepare import prepare
from smactl.mcaplog import read_log
from smactl.model.identify.thermal import current_range, thermal_for_wire
from smactl.runlog import RunData
from smactl.runner import ActuatorSpec, ControlLoop

ENV = {"RUNTIME_DIRECTORY": "/run/test-smactl", "LOGS_DIRECTORY": "/var/log/test-smactl"}
SUPPLY_V = 12.0
#: The wire: 0.5 mm x 1 m, its convection by Morgan's law for 0.5 mm, the spring scaled with the
#: cross-section (the default's stresses), so the default model's curves in temperature hold.
WIRE = {
    "diameter_m": 0.5e-3,
    "length_m": 1.0,
    "h_ref_w_per_m2_k": 37.74,
    "spring_k_n_per_m": 193.7,
    "spring_force_n": 34.3,
}


def pwm_model(path: Path, kind: str = "pwm", supply_v: float = SUPPLY_V) -> Path:
    """The built-in model's curves on the 0.5 mm x 1 m wire's datasheet thermal model, driven by
    `kind`; its identified range carried over to that input (`current_range`)."""
    doc = json.loads(builtin_model_path().read_text())
    th = thermal_for_wire(WIRE["diameter_m"], WIRE["length_m"]).with_input(kind, supply_v)
    lo, hi = current_range(th)
    doc["thermal"] = json.loads(th.to_json())
    doc["provenance"] = {"identify": {"i_min_a": lo, "i_max_a": hi}, "source": __name__}
    path.write_text(json.dumps(doc, indent=1))
    return path


def plant_file(path: Path) -> Path:
    """The simulated wire with its PWM driver, as a plant file."""
    params = "\n".join(f"{k} = {v!r}" for k, v in WIRE.items())
    path.write_text(
        f'preset = "flexinol_90c"\ninput = "pwm"\nsupply_v = {SUPPLY_V}\n[params]\n{params}\n'
    )
    return path


def test_the_model_file_records_the_input_and_old_files_are_current(tmp_path: Path) -> None:
    m = _core.Model.from_json(pwm_model(tmp_path / "m.json").read_text())
    assert (m.thermal.input, m.thermal.supply_v, m.thermal.input_unit) == ("pwm", 12.0, "duty")
    thermal = json.loads(m.to_json())["thermal"]
    assert thermal["input"] == {"kind": "pwm", "supply_v": 12.0, "unit": "duty"}
    old = _core.Model.from_json(builtin_model_path().read_text())
    assert old.thermal.input == "current" and "input" not in json.loads(old.to_json())["thermal"]
    lo, hi = current_range(m.thermal)
    assert 0.0 < lo < hi <= 0.3, (lo, hi)  # duty of 12 V for this wire's 36-130 C


def test_pwm_wire_tracks_steps_in_closed_loop_through_smactl_sim(tmp_path: Path, capsys) -> None:
    model, plant = pwm_model(tmp_path / "m.json"), plant_file(tmp_path / "wire.toml")
    out = tmp_path / "steps.mcap"
    args = ["sim", "steps", "--model", str(model), "--plant", str(plant), "--quiet"]
    assert main([*args, "--duration", "400", "--out", str(out)]) == 0
    run = RunData.from_mcap(out)
    a = run.actuator()
    assert set(a.state["fault"]) == {"none"}
    duty = a.control["command_a"]
    lo, hi = current_range(_core.Model.from_json(model.read_text()).thermal)
    assert np.all((duty >= lo - 1e-12) & (duty <= hi + 1e-12)), (duty.min(), duty.max())
    assert duty.max() > 0.5 * hi  # it did drive the wire hot
    # The logged power is the model's D Vs^2 / R with the R of the period (measured V/I).
    r = a.state["resistance_ohm"]
    power = a.control["power_w"]
    ok = np.isfinite(r) & np.isfinite(power)
    assert ok.mean() > 0.99
    assert np.allclose(power[ok], duty[ok] * SUPPLY_V**2 / r[ok], rtol=1e-9)
    f = metrics_for_run(run)
    assert f["settled_rms"] < 1e-3 and f["unsettled_steps"] <= 1, f
    print(f"pwm steps: settled rms {f['settled_rms']:.2e}, rms {f['rms']:.2e}")


def _config(tmp_path: Path, **actuator: Any) -> dict[str, Any]:
    plant = {"preset": "flexinol_90c", "params": WIRE, "input": "pwm", "supply_v": SUPPLY_V}
    return {
        "daq": {"backend": "sim", "options": {"plants": {"w": plant}}},
        "actuator": [{"name": "w", **actuator}],
    }


def test_config_sets_the_input_and_limits_in_its_unit(tmp_path: Path) -> None:
    current = pwm_model(tmp_path / "current.json", kind="current", supply_v=0.0)
    c = validate_config(
        _config(tmp_path, model=str(current), input="pwm", supply_v=12.0, u_min=0.02, u_max=0.25),
        env=ENV,
    )
    (prepared,) = prepare(c)
    # The model the actuator runs (and the log attaches) is driven by the config's input.
    thermal = json.loads(prepared.model_bytes)["thermal"]
    assert thermal["input"] == {"kind": "pwm", "supply_v": 12.0, "unit": "duty"}
    settings = json.loads(prepared.spec.settings_json)
    assert (settings["u_min_a"], settings["u_max_a"]) == (0.02, 0.25)
    # The current input's config keys keep working (and mean A).
    old = validate_config({"actuator": [{"name": "w", "u_min_a": 0.2, "u_max_a": 0.4}]}, env=ENV)
    assert old.actuator[0].limits() == (0.2, 0.4)


@pytest.mark.parametrize(
    ("actuator", "says"),
    [
        ({"input": "pwm", "supply_v": 12.0, "u_max_a": 0.3}, "u_max_a are the current input"),
        ({"input": "pwm", "supply_v": 12.0, "u_min": 0.0, "u_max": 1.5}, "at most 1.0 duty"),
        ({"input": "voltage", "supply_v": 12.0, "u_min": 0.0, "u_max": 5.0}, "only a pwm input"),
        ({"input": "pwm", "u_max": 0.2}, "set both u_min and u_max"),
        ({"input": "power", "u_min": 0.0, "u_max": 500.0}, "at most 200.0 W"),
    ],
)
def test_config_refuses_limits_not_in_the_inputs_unit(tmp_path: Path, actuator, says) -> None:
    with pytest.raises(ConfigError, match=says) as err:
        validate_config(_config(tmp_path, **actuator), env=ENV)
    assert err.value.problems[0].key.startswith("actuator[0]")


def test_limits_of_the_models_input_are_checked_against_its_ceiling(tmp_path: Path) -> None:
    """With `input` unset the ceiling is the model's input's: 150 W is fine for a power model,
    a duty of 1.5 is not for a pwm one."""
    power = pwm_model(tmp_path / "p.json", kind="power", supply_v=0.0)
    sim = {"backend": "sim", "options": {"plants": {"w": {"input": "power"}}}}
    c = validate_config(
        {**_config(tmp_path, model=str(power), u_min=0.5, u_max=150.0), "daq": sim}, env=ENV
    )
    assert json.loads(prepare(c)[0].spec.settings_json)["u_max_a"] == 150.0
    pwm = pwm_model(tmp_path / "m.json")
    c = validate_config(_config(tmp_path, model=str(pwm), u_min=0.02, u_max=1.5), env=ENV)
    with pytest.raises(ConfigError, match=r"u_max = 1\.5: at most 1\.0 duty for a pwm input"):
        prepare(c)


def test_a_pwm_model_needs_limits_in_duty(tmp_path: Path) -> None:
    model = pwm_model(tmp_path / "m.json")
    c = validate_config(_config(tmp_path, model=str(model)), env=ENV)
    with pytest.raises(
        ConfigError, match=r"actuator\[0\]\.u_max.*input is pwm: set u_min and u_max"
    ):
        prepare(c)
    c = validate_config(_config(tmp_path, model=str(model), u_min=0.02, u_max=0.25), env=ENV)
    assert json.loads(prepare(c)[0].model_bytes)["thermal"]["input"]["kind"] == "pwm"


@pytest.mark.parametrize(
    "daq",
    [
        {"backend": "sim", "options": {}},
        {"backend": "sim", "options": {"plants": {"w": {"input": "voltage"}}}},
        {"backend": "can", "options": {"interface": "virtual", "channel": "x"}},
    ],
)
def test_the_backends_driver_must_be_the_actuators_input(tmp_path: Path, daq) -> None:
    """A pwm actuator on a simulated plant or a CAN channel driven by something else (a
    current, the default) is refused before anything is driven, naming both."""
    model = pwm_model(tmp_path / "m.json")
    c = validate_config(
        {**_config(tmp_path, model=str(model), u_min=0.02, u_max=0.25), "daq": daq}, env=ENV
    )
    with pytest.raises(ConfigError, match=r"actuator\[0\]\.input = 'pwm': the (sim|can) backend"):
        prepare(c)
    can = {"backend": "can", "options": {**daq["options"], "inputs": {"w": "pwm"}}}
    if daq["backend"] == "can":
        c = validate_config(
            {**_config(tmp_path, model=str(model), u_min=0.02, u_max=0.25), "daq": can}, env=ENV
        )
        assert prepare(c)[0].spec.name == "w"


def test_pwm_closed_loop_through_the_can_emulators_duty_signal(tmp_path: Path) -> None:
    """The control loop (MPC, duty limits) on the `can` backend with a PWM channel against the
    device emulator on a virtual bus, in real time: Duty frames, not Current, and the wire
    held near the setpoint."""
    # The emulator's wire, ten times faster than Table 2.1's, PWM from a 2 V supply.
    wire = WireParams(heat_capacity_j_per_k=0.03166 * 0.8368 / 10, supply_v=2.0)
    bus = f"smactl-test-{uuid.uuid4().hex}"
    th = _core.ThermalParams(
        mass_g=0.03166 / 10, h0=55.0, h2=0.0, resistance_ohm=2.0, input="pwm", supply_v=2.0
    )
    doc = json.loads(builtin_model_path().read_text())
    doc["thermal"] = json.loads(th.to_json())
    model_json = json.dumps(doc)
    lo, hi = th.input_for_power(0.05, 2.0), th.input_for_power(0.6, 2.0)
    # A PI in duty per strain (IMC for this wire: -0.8 strain per unit duty at 72 C, tau 0.6 s).
    pid = {"kp": -2.0, "ti": 0.6, "td": 0.0, "tt": 0.6}
    settings = json.dumps({"u_min_a": lo, "u_max_a": hi, "pid": pid})
    emu = DeviceEmulator("virtual", bus, channels=1, period_s=0.01, wire=wire).start()
    backend = CanBackend(interface="virtual", channel=bus, timeout_s=0.25, inputs={"w": "pwm"})
    logged: list[tuple[str, dict[str, Any]]] = []
    try:
        backend.open(["w"])
        loop = ControlLoop(
            backend,
            [ActuatorSpec("w", model_json, settings, "default", "pid")],
            0.03,
            lambda topic, msg: logged.append((topic, msg)),
        )
        target = wire.strain(72.0)
        loop.set_setpoint("w", target)
        end = time.monotonic() + 12.0
        while time.monotonic() < end:
            loop.period()
            time.sleep(0.03)
        strain = [m["strain"] for t, m in logged if t == "/sma/w/state" and "strain" in m]
        commands = [m["command_a"] for t, m in logged if t == "/sma/w/control"]
    finally:
        backend.close()
        emu.stop()
    assert emu.error is None, emu.error
    frames = [c for c in emu.commands if c["Enable"]]
    assert frames and all(c["Drive"] == 1 and c["Current"] == 0.0 for c in frames)
    assert max(c["Duty"] for c in frames) == pytest.approx(max(commands), abs=2e-5)
    assert all(lo - 1e-9 <= u <= hi + 1e-9 for u in commands if u > 0)
    tail = np.asarray(strain[-100:])
    err = float(np.sqrt(np.mean((tail - target) ** 2)))
    assert math.isfinite(err) and err < 5e-4, (err, target, tail[-5:])
    print(f"can pwm: target {target:.4f}, last 3 s rms error {err:.2e}")


def test_smactl_run_drives_a_pwm_sim_wire(tmp_path: Path, sockdir: Path) -> None:
    """`smactl run` (a real subprocess) on the sim backend with the PWM wire: MPC in duty, the
    commands within the configured duty range, the log valid under its schemas with `power_w`
    beside each command, and a clean stop at zero."""
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    model = pwm_model(tmp_path / "m.json")
    plant = {"preset": "flexinol_90c", "params": WIRE, "input": "pwm", "supply_v": SUPPLY_V}
    actuator = {
        "name": "wire1",
        "model": model,
        "input": "pwm",
        "supply_v": SUPPLY_V,
        "u_min": 0.02,
        "u_max": 0.25,
        "setpoint": 0.03,
    }
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=logs,
        actuators=[actuator],
        options={"plants": {"wire1": plant}},
    )
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        st = d.wait_until(3.0)
        a = st["actuators"]["wire1"]
        assert a["fault"] == "none" and 0.02 <= a["command_a"] <= 0.25, a
        assert d.stop() == 0
    finally:
        d.kill()
    log = read_log(only_log(logs))
    assert log.complete
    validate_all(log)
    control = [m.data for m in log.messages if m.topic == "/sma/wire1/control"]
    duty = [c["command_a"] for c in control]
    assert max(duty) > 0.02 and all(u == 0.0 or 0.02 <= u <= 0.25 for u in duty)
    assert duty[-1] == 0.0  # the stop's zeroing period
    assert sum(c.get("power_w") is not None for c in control) > 0.9 * len(control)
    (attached,) = [v for k, v in log.attachments.items() if k.startswith("model/")]
    assert json.loads(attached)["thermal"]["input"]["kind"] == "pwm"


def test_identify_a_pwm_wire_in_duty_then_track_with_it(tmp_path: Path) -> None:
    """`smactl identify` on the PWM wire runs the protocol in duty (its range the thesis's
    36-130 C carried over through D Vs^2 / R), records the input in the model, and `smactl sim`
    tracks with that model (4 levels per family, to keep it short)."""
    plant, model, log = (
        plant_file(tmp_path / "wire.toml"),
        tmp_path / "id.json",
        tmp_path / "id.mcap",
    )
    args = ["identify", "--plant", str(plant), "--levels", "4", "--settle", "60", "--quiet"]
    assert main([*args, "--out", str(model), "--log", str(log)]) == 0
    doc = json.loads(model.read_text())
    assert doc["thermal"]["input"] == {"kind": "pwm", "supply_v": 12.0, "unit": "duty"}
    ident = doc["provenance"]["identify"]
    assert (ident["i_min_a"], ident["i_max_a"]) == (0.022, 0.242)
    duty = RunData.from_mcap(log).actuator().state["command_a"]
    assert np.nanmax(duty) == pytest.approx(0.242) and np.nanmin(duty) >= 0.0
    out = tmp_path / "steps.mcap"
    sim = ["sim", "steps", "--model", str(model), "--plant", str(plant), "--quiet"]
    assert main([*sim, "--duration", "400", "--out", str(out)]) == 0
    run = RunData.from_mcap(out)
    assert set(run.actuator().state["fault"]) == {"none"}
    f = metrics_for_run(run)
    assert f["settled_rms"] < 1e-3, f  # 2.5e-4 seen, 5 of 9 steps settled in 400 s


@settings(max_examples=300, deadline=None)
@given(
    duty=st.floats(0.0, 1.0),
    measured=st.one_of(st.floats(-5.0, 150.0), st.just(math.nan)),
    nominal=st.one_of(st.floats(1.0, 100.0), st.just(math.nan)),
    u_max=st.floats(0.01, 1.0),
)
def test_a_duty_on_a_measured_supply_is_bounded(
    duty: float, measured: float, nominal: float, u_max: float
) -> None:
    from smactl.runner.supply import FACTOR_MAX, FACTOR_MIN, sent_duty

    d = sent_duty(duty, measured, nominal, u_max)
    usable = math.isfinite(measured) and 0 < measured <= 100 and math.isfinite(nominal)
    if not usable or duty == 0.0:
        assert d is None
        return
    assert d is not None and d <= u_max
    assert min(duty * FACTOR_MIN, u_max) - 1e-15 <= d <= duty * FACTOR_MAX + 1e-15
    r = nominal / measured  # a supply of 1e-169 V is corrected too, at FACTOR_MAX: no overflow
    if FACTOR_MIN < r * r < FACTOR_MAX and d < u_max:
        assert d * measured * measured == pytest.approx(duty * nominal * nominal, rel=1e-12)


def test_a_sagging_supply_is_measured_and_each_duty_corrected(tmp_path: Path) -> None:
    """The PWM wire on a supply that falls by half its value per unit duty, reporting it: the
    loop sends each duty on the measured supply (`command_sent`), the MPC's command stays in
    the model's supply."""
    model = pwm_model(tmp_path / "m.json")
    params = "\n".join(f"{k} = {v!r}" for k, v in WIRE.items())
    plant = tmp_path / "wire.toml"
    plant.write_text(
        f'preset = "flexinol_90c"\ninput = "pwm"\nsupply_v = {SUPPLY_V}\nsupply_sag = 0.5\n'
        f"[params]\n{params}\n"
    )
    out = tmp_path / "steps.mcap"
    sim = ["sim", "steps", "--model", str(model), "--plant", str(plant), "--quiet"]
    assert main([*sim, "--duration", "200", "--out", str(out)]) == 0
    a = RunData.from_mcap(out).actuator()
    assert set(a.state["fault"]) == {"none"}
    u, sent, vs = a.control["command_a"], a.control["command_sent"], a.state["supply_v"]
    _, hi = current_range(_core.Model.from_json(model.read_text()).thermal)
    driven = u > 0
    assert (
        driven.sum() > 100 and np.all(np.isfinite(sent[driven])) and np.all(np.isnan(sent[~driven]))
    )
    assert np.all((vs <= SUPPLY_V) & (vs >= SUPPLY_V * (1 - 0.5 * hi) - 1e-9))
    want = np.minimum(u * np.clip((SUPPLY_V / vs) ** 2, 0.25, 2.0), hi)
    assert np.allclose(sent[driven], want[driven], rtol=1e-12, atol=0)
    assert np.all(sent[driven] >= u[driven] - 1e-15)  # a sagging supply: never a smaller duty
