"""The TOML config: defaults, strictness, error messages naming key/value/reason, the example."""

import os
import re
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from smactl import config as cfg
from smactl.config.load import load_config, validate_config
from smactl.config.paths import default_socket_path
from smactl.config.problems import ConfigError
from smactl.config.schema import ActuatorConfig, Config, DaemonConfig, DaqConfig, SensorConfig
from smactl.daq.plugins import check_report

EXAMPLE = resources.files("smactl") / "data" / "smactl.example.toml"
ENV = {"RUNTIME_DIRECTORY": "/run/test-smactl", "LOGS_DIRECTORY": "/var/log/test-smactl"}


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "smactl.toml"
    path.write_text(text)
    return path


def problems(text: str, tmp_path: Path) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text), env=ENV)
    return [str(p) for p in info.value.problems]


def test_minimal_file_gets_documented_defaults(tmp_path):
    c = load_config(write(tmp_path, '[[actuator]]\nname = "w"\n'), env=ENV)
    a = c.actuator[0]
    assert (a.u_min_a, a.u_max_a, a.temp_max_c, a.mode) == (0.15, 0.5, 120.0, "mpc")
    assert c.daemon.period_s == 0.03
    assert a.stale_timeout_s == pytest.approx(3 * 0.03)
    assert c.daq.backend == "sim" and c.daq.options == {}
    assert c.daemon.socket == Path("/run/test-smactl/smactl.sock")
    assert c.daemon.log_dir == Path("/var/log/test-smactl")
    assert c.source == (tmp_path / "smactl.toml").resolve()
    assert c.text is not None and "actuator" in c.text


def test_example_config_is_valid_and_uses_sim(tmp_path):
    c = load_config(Path(str(EXAMPLE)), env=ENV)
    assert c.daq.backend == "sim"
    assert c.actuator_names() == ["wire1"]
    assert c.actuator[0].setpoint == 0.02


def test_example_documents_every_key():
    text = Path(str(EXAMPLE)).read_text()
    for model in (DaemonConfig, DaqConfig, ActuatorConfig, SensorConfig):
        for key, field in model.model_fields.items():
            assert field.description, f"{model.__name__}.{key} has no description"
            if key == "options":
                assert "[daq.options]" in text
            elif key in ("mpc", "ekf", "pid", "correction"):
                assert f"[actuator.{key}]" in text
            else:
                assert re.search(rf"^#? ?{key} = ", text, re.M), f"{key} missing from example"


def test_every_error_names_key_value_and_reason(tmp_path):
    text = """
[daemon]
period_s = "0.03"
log_flush_s = 2.0
colour = "blue"

[daq]
backend = "not a backend"

[[actuator]]
name = "left"
u_min_a = 0.6
mode = "bang-bang"
mpc = { horizon = [1, 2] }

[[actuator]]
name = "left"
u_max_a = 7.0

[[actuator]]
name = "bad name!"
strain_min = 0.02
strain_max = 0.01

[[sensor]]
name = "shaft"
calibration = "missing.json"
"""
    got = problems(text, tmp_path)
    expected = [
        r"^daemon\.period_s = '0\.03': Input should be a valid number",
        r"^daemon\.log_flush_s = 2\.0: Input should be less than or equal to 1",
        r"^daemon\.colour = 'blue': unknown key \(allowed: period_s, ",
        r"^daq\.backend = 'not a backend': must be one of sim, can, replay, fault, camera or "
        r"'module:Class'",
        r"^actuator\[0\]\.u_max_a = 0\.5: must be greater than u_min_a \(0\.6\) "
        r"\(actuator 'left'\)",
        r"^actuator\[0\]\.mode = 'bang-bang': Input should be 'mpc', 'pid' or 'open-loop'",
        r"^actuator\[0\]\.mpc\.horizon = \[1, 2\]: must be a number, a boolean or a string",
        r"^actuator\[1\]\.u_max_a = 7\.0: Input should be less than or equal to 6\.5",
        r"^actuator\[1\]\.name = 'left': duplicate actuator name \(also actuator\[0\]\)",
        r"^actuator\[2\]\.name = 'bad name!': must be 1-64 characters",
        r"^actuator\[2\]\.strain_max = 0\.01: must be greater than strain_min \(0\.02\)",
        r"^sensor\[0\]\.calibration = 'missing\.json': file not found: .*missing\.json",
    ]
    for pattern in expected:
        assert any(re.search(pattern, p) for p in got), f"{pattern!r} not in {got}"
    assert len(got) == len(expected), got


def test_unknown_section_wrong_shapes_and_empty(tmp_path):
    got = problems('daemon = 3\nextra = 1\nactuator = "x"\n', tmp_path)
    assert "extra = 1: unknown section (allowed: daemon, daq, actuator, sensor)" in got
    assert "daemon = 3: must be a table ([daemon])" in got
    assert "actuator = 'x': must be an array of tables ([[actuator]])" in got
    assert problems("[daemon]\n", tmp_path) == [
        "actuator: at least one [[actuator]] or [[sensor]] is required"
    ]
    assert problems("[[actuator]]\nu_min_a = 0.1\n", tmp_path) == [
        "actuator[0].name: required key is missing"
    ]


def test_numbers_are_strict_and_finite(tmp_path):
    got = problems('[[actuator]]\nname = "w"\nu_max_a = true\ntemp_max_c = nan\n', tmp_path)
    assert any(
        p.startswith("actuator[0].u_max_a = True: Input should be a valid number") for p in got
    )
    assert any(p.startswith("actuator[0].temp_max_c = nan:") for p in got)


def test_stale_timeout_must_cover_a_period(tmp_path):
    got = problems(
        '[daemon]\nperiod_s = 0.05\n[[actuator]]\nname = "w"\nstale_timeout_s = 0.02\n', tmp_path
    )
    assert got == [
        "actuator[0].stale_timeout_s = 0.02: must be at least one period (daemon.period_s = "
        "0.05) (actuator 'w')"
    ]


def test_setpoint_must_be_in_range(tmp_path):
    got = problems('[[actuator]]\nname = "w"\nsetpoint = 0.07\n', tmp_path)
    assert got == [
        "actuator[0].setpoint = 0.07: must be within [strain_min, strain_max] = [0.0, 0.05] "
        "(actuator 'w')"
    ]


def test_relative_paths_are_relative_to_the_config_file(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "w.json").write_text("{}")
    (tmp_path / "cal.json").write_text("{}")
    text = (
        '[daemon]\nlog_dir = "logs"\nsocket = "run/s.sock"\n'
        '[[actuator]]\nname = "w"\nmodel = "models/w.json"\n'
        '[[sensor]]\nname = "s"\ncalibration = "cal.json"\n'
    )
    other = tmp_path / "elsewhere"
    other.mkdir()
    cwd = os.getcwd()
    os.chdir(other)  # the working directory must not matter
    try:
        c = load_config(write(tmp_path, text), env=ENV)
    finally:
        os.chdir(cwd)
    base = tmp_path.resolve()
    assert c.actuator[0].model == base / "models" / "w.json"
    assert c.sensor[0].calibration == base / "cal.json"
    assert c.daemon.log_dir == base / "logs"
    assert c.daemon.socket == base / "run" / "s.sock"


@pytest.mark.parametrize(("backend", "key"), [("replay", "log"), ("can", "dbc")])
def test_backend_file_options_are_relative_to_the_config_file(tmp_path, backend, key):
    text = f'[daq]\nbackend = "{backend}"\n[daq.options]\n{key} = "data/f.bin"\n'
    text += '[[actuator]]\nname = "w"\n'
    other = tmp_path / "elsewhere"
    other.mkdir()
    cwd = os.getcwd()
    os.chdir(other)
    try:
        c = load_config(write(tmp_path, text), env=ENV)
    finally:
        os.chdir(cwd)
    assert c.daq.options[key] == str(tmp_path.resolve() / "data" / "f.bin")
    # Absolute paths and other backends' options are left as written.
    c = validate_config(
        {"daq": {"backend": "sim", "options": {key: "x"}}, "actuator": [{"name": "w"}]}
    )
    assert c.daq.options[key] == "x"


def test_passthrough_tables_accept_scalars(tmp_path):
    text = (
        '[[actuator]]\nname = "w"\n[actuator.mpc]\npreset = "thesis"\nn2 = 3\nlambda = 0.025\n'
        "[actuator.ekf]\nenabled = false\n"
    )
    c = load_config(write(tmp_path, text), env=ENV)
    assert c.actuator[0].mpc == {"preset": "thesis", "n2": 3, "lambda": 0.025}
    assert c.actuator[0].ekf == {"enabled": False}


def test_invalid_toml_and_missing_file(tmp_path):
    got = problems("[daemon\n", tmp_path)
    assert len(got) == 1 and got[0].startswith("<file> = ") and "invalid TOML" in got[0]
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.toml")


def test_socket_default_order(tmp_path):
    assert default_socket_path({"RUNTIME_DIRECTORY": "/a:/b"}) == Path("/a/smactl.sock")
    run = tmp_path / "run-smactl"
    run.mkdir()
    assert default_socket_path({"XDG_RUNTIME_DIR": "/x"}, run) == run / "smactl.sock"
    missing = tmp_path / "absent"
    assert default_socket_path({"XDG_RUNTIME_DIR": "/x"}, missing) == Path("/x/smactl/smactl.sock")
    assert default_socket_path({}, missing) == Path(f"/tmp/smactl-{os.getuid()}/smactl.sock")


def test_config_built_in_code_is_checked_too():
    with pytest.raises(ValueError, match=r"duplicate actuator name"):
        Config(actuator=[ActuatorConfig(name="a"), ActuatorConfig(name="a")])
    c = Config(actuator=[ActuatorConfig(name="a")])
    assert c.get_actuator("a") is c.actuator[0] and c.get_actuator("b") is None


def test_check_report(tmp_path):
    code, text = check_report(write(tmp_path, '[[actuator]]\nname = "w"\n[daq]\nbackend = "can"\n'))
    assert code == 0 and "ok (backend can" in text
    code, text = check_report(
        write(
            tmp_path, '[[actuator]]\nname = "w"\n[daq]\nbackend = "can"\n[daq.options]\nbogus = 1\n'
        )
    )
    assert code == 1 and "daq.options.bogus = 1: unknown key" in text
    code, text = check_report(
        write(tmp_path, '[[actuator]]\nname = "w"\n[daq]\nbackend = "no_such_mod:X"\n')
    )
    assert (
        code == 1 and "daq.backend = 'no_such_mod:X': no_such_mod:X: cannot import module" in text
    )


names = st.text(alphabet="abcXYZ019_-", min_size=1, max_size=12)


@given(
    u_min=st.floats(-1.0, 3.0),
    u_max=st.floats(-1.0, 3.0),
    s_min=st.floats(-0.2, 0.2),
    s_max=st.floats(-0.2, 0.2),
    name=names,
)
def test_limits_property(u_min, u_max, s_min, s_max, name):
    """A config is accepted exactly when the documented limits hold."""
    data = {
        "actuator": [
            {
                "name": name,
                "u_min_a": u_min,
                "u_max_a": u_max,
                "strain_min": s_min,
                "strain_max": s_max,
            }
        ]
    }
    ok = (
        0 <= u_min < u_max <= cfg.HARD_MAX_CURRENT_A
        and -cfg.STRAIN_LIMIT <= s_min < s_max <= cfg.STRAIN_LIMIT
    )
    try:
        c = validate_config(data, env=ENV)
    except ConfigError as err:
        assert not ok, str(err)
        assert all(p.key.startswith("actuator[0].") for p in err.problems)
    else:
        assert ok
        a = c.actuator[0]
        assert a.current_in_range(u_min) and a.current_in_range(u_max)
        assert not a.current_in_range(u_max + 1e-9)


def test_problem_shows_the_value_as_read(tmp_path):
    got = problems('[[actuator]]\nname = "w"\nu_min_a = -0.5\n', tmp_path)
    assert got == [
        "actuator[0].u_min_a = -0.5: Input should be greater than or equal to 0 (actuator 'w')"
    ]


def test_daemon_doc_lists_every_key():
    doc = (Path(__file__).parent.parent / "docs" / "daemon.md").read_text()
    for model in (DaemonConfig, DaqConfig, ActuatorConfig, SensorConfig):
        for key in model.model_fields:
            assert f"| `{key}` |" in doc, f"{key} missing from daemon.md"
