"""Every crash the fuzzers found (fuzz/README.md), kept as a plain test of the product: the input
as the fuzzer first saw it (shortened where the rest did not matter) and what must happen
instead."""

from __future__ import annotations

import json
import re
import signal
import socket
from pathlib import Path

import pytest

from daemon_helpers import DaemonProc, make_config, sim_actuator, write_model
from smactl.config import ConfigError, load_config, validate_config
from smactl.loop.control import RequestValidator
from smactl.loop.control.protocol import RefusalError
from smactl.loop.daemon.prepare import check as config_check
from smactl.mcaplog import decode_message, encode_message, read_log
from smactl.model.files import ModelError, load_model

SECRET = "7.31337"


@pytest.fixture
def validator(tmp_path: Path) -> RequestValidator:
    config = validate_config(
        {"daemon": {"log_dir": str(tmp_path)}, "actuator": [{"name": "left"}]}, base_dir=tmp_path
    )
    return RequestValidator(config)


@pytest.mark.parametrize("quantity", ["strain", "current"])
def test_traj_file_out_of_range_does_not_repeat_the_files_values(validator, tmp_path, quantity):
    """fuzz `protocol`: `traj: its current spans [0.01, 7.31337] A, outside ...` gave the
    client the extremes of a file the daemon read for it (one it may not read itself)."""
    path = tmp_path / "private.csv"
    path.write_text(f"0,0.01\n1,{SECRET}\n")
    path.chmod(0o600)
    request = {"cmd": "traj", "actuator": "left", "quantity": quantity, "kind": "file"}
    with pytest.raises(RefusalError) as refused:
        validator.command({**request, "path": str(path)})
    assert "outside the configured range" in refused.value.reason
    assert SECRET not in refused.value.reason and "0.01" not in refused.value.reason
    # Inline samples are the client's own: their span is still said.
    with pytest.raises(RefusalError, match=r"spans \[0.01, 7.31337\]"):
        validator.command({**request, "samples": [[0, 0.01], [1, float(SECRET)]]})


@pytest.mark.parametrize("value", ["1.5", "7", "true", "2020-01-01"])
@pytest.mark.parametrize("key", ["actuator", "sensor"])
def test_a_table_array_given_as_a_scalar_is_a_problem(tmp_path, key, value):
    """fuzz `config`: `actuator = 1.5` ended `load_config` in `TypeError: 'float' object is
    not iterable` (the duplicate-name check enumerated it)."""
    path = tmp_path / "smactl.toml"
    path.write_text(f"{key} = {value}\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert any(p.key == key and "array of tables" in p.reason for p in err.value.problems)


@pytest.mark.parametrize("key", ["model", "calibration"])
def test_a_file_name_too_long_is_a_problem(tmp_path, key):
    """fuzz `config`: `model = "aaa...a"` (300 characters) ended `load_config` in `OSError:
    [Errno 36] File name too long` from `Path.is_file`."""
    table = "actuator" if key == "model" else "sensor"
    path = tmp_path / "smactl.toml"
    write_model(tmp_path / "model.json")
    path.write_text(f'[[{table}]]\nname = "a1"\n{key} = "{"a" * 300}"\n')
    with pytest.raises(ConfigError) as err:
        load_config(path)
    [problem] = err.value.problems
    assert problem.key == f"{table}[0].{key}"
    assert "File name too long" in problem.reason


def test_a_model_file_that_is_not_utf8_is_a_model_error(tmp_path):
    """fuzz `model`: a model file with a byte that is not UTF-8 ended `load_model` in
    `UnicodeDecodeError` (and its message would quote the byte)."""
    path = write_model(tmp_path / "model.json")
    path.write_bytes(b"\xb4" + path.read_bytes())
    with pytest.raises(ModelError, match="not UTF-8 text") as err:
        load_model(path)
    assert "0xb4" not in str(err.value)


#: JSON text may escape a lone surrogate (`\\udf72`); the string it gives has no UTF-8 form.
SURROGATE_LINES = (
    b'{"cmd": "status", "id": "\\u00fb|\\udf72"}',
    b'{"cmd": "\\udc00"}',
)


def test_a_request_with_a_lone_surrogate_is_on_commands(tmp_path, sockdir, model_file):
    """fuzz `daemon`: a request whose id (or cmd) held a lone surrogate was answered but never
    logged: orjson refused the `/commands` message and the writer counted it unencodable."""
    config = make_config(
        tmp_path / "smactl.toml",
        socket_path=sockdir / "s.sock",
        log_dir=tmp_path / "logs",
        actuators=[sim_actuator(model_file)],
    )
    d = DaemonProc(config, sockdir / "s.sock")
    try:
        d.wait_ready()
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(10)
            s.connect(str(sockdir / "s.sock"))
            replies = []
            for line in SURROGATE_LINES:
                s.sendall(line + b"\n")
                replies.append(json.loads(s.makefile("rb").readline()))
        assert [r["ok"] for r in replies] == [False, False], replies  # both refused, both logged
        assert d.stop(signal.SIGTERM) == 0
    finally:
        d.kill()
    [log] = (tmp_path / "logs").glob("*.mcap")
    logged = {m["request"]: m for m in read_log(log, ["/commands"]).topic("/commands")}
    for line in SURROGATE_LINES:
        assert line.decode() in logged, line
    assert logged[SURROGATE_LINES[0].decode()]["id"] == "\u00fb|\\udf72"


def test_the_log_encoder_writes_a_lone_surrogate_as_its_escape():
    msg = {"t": 1.0, "id": "a\udf72", "request": "x"}
    assert decode_message(encode_message(msg))["id"] == "a\\udf72"


def test_config_check_of_a_socket_dir_name_too_long_is_a_problem(tmp_path, model_file):
    """fuzz `config` (seed 2): `socket = "/tmp999...9/s.sock"` (a directory name of 300
    characters) ended `smactl config check` in `OSError: [Errno 36] File name too long` from
    `Path.exists`."""
    socket_path = Path("/tmp" + "9" * 300) / "s.sock"
    config = make_config(
        tmp_path / "smactl.toml",
        socket_path=socket_path,
        log_dir=tmp_path / "logs",
        actuators=[sim_actuator(model_file)],
    )
    with pytest.raises(ConfigError) as err:
        config_check(config)
    reasons = [p.reason for p in err.value.problems if p.key == "daemon.socket"]
    assert any("File name too long" in r for r in reasons), err.value.problems


def _bench_mapping(tmp_path: Path, file: str) -> Path:
    """The bench fixtures' CSV mapping, its first record reading `file`, in `tmp_path`."""
    bench = Path(__file__).resolve().parent / "data" / "bench" / "bench_csv.toml"
    text = bench.read_text().replace('file = "csv/major_loop_duty.csv"', f'file = "{file}"')
    path = tmp_path / "map.toml"
    path.write_text(text)
    return path


def test_import_of_a_file_under_an_unknown_users_home_is_a_problem(tmp_path):
    """fuzz `importing` (seed 1): `file = "~nosuchuser/x"` ended `smactl import` in
    `RuntimeError: Could not determine home directory.` from `Path.expanduser`."""
    from smactl.importing import load_mapping

    with pytest.raises(ConfigError) as err:
        load_mapping(_bench_mapping(tmp_path, "~nosuchuser/x"))
    [problem] = err.value.problems
    assert problem.key == "record[0].file" and "no such user" in problem.reason


def test_import_of_a_csv_that_is_not_utf8_is_an_import_error(tmp_path):
    """fuzz `importing` (seed 1): a byte 0xed in the recording ended `smactl import` in
    `UnicodeDecodeError` from the CSV reader."""
    from smactl.importing import ImportDataError, import_mapping

    (tmp_path / "rec.csv").write_bytes(b"t_s,duty\n0,0\n0.001,\xed\n")
    with pytest.raises(ImportDataError, match=r"rec\.csv: not utf-8 text \(byte \d+"):
        import_mapping(_bench_mapping(tmp_path, "rec.csv"), tmp_path / "out")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"normals_spread_deg": 10**400}, "normals_spread_deg = 1000"),
        ({"rms_px": 10**400}, "rms_px = 1000"),
        ({"views": 3}, "views = 3, a list of {name, rms_px} expected"),
        ({"views": [{"name": "a", "rms_px": {}}]}, "views: rms_px = {}, a finite number"),
        ({"camera_matrix": {"fx": 1}}, "camera_matrix = {'fx': 1}, a 3 x 3 matrix"),
        ({"camera_matrix": [[10**400, 0, 1], [0, 1, 1], [0, 0, 1]]}, "camera_matrix = [[1000"),
        ({"image_size": [True, 776]}, "image_size = [True, 776]"),
    ],
)
def test_a_calibration_file_with_odd_numbers_is_a_camera_error(tmp_path, change, message):
    """fuzz `camera`: a huge integer, a dict where a number goes and a list of views that is
    not one escaped `load_calibration` as OverflowError / TypeError."""
    from smactl.camera import CameraError
    from smactl.camera.calibration import Calibration, load_calibration
    from smactl.camera.lens import THESIS_LENS

    path = tmp_path / "cal.json"
    Calibration(THESIS_LENS, 0.03, []).save(path)
    doc = {**json.loads(path.read_text()), **change}
    path.write_text(json.dumps(doc))
    with pytest.raises(CameraError, match=f"^{re.escape(str(path))}: .*{re.escape(message)}"):
        load_calibration(path)
    path.write_text('{"a":' * 5000)
    with pytest.raises(CameraError, match="not JSON"):
        load_calibration(path)


def test_a_lens_whose_undistortion_is_not_finite_gives_a_bad_sample():
    """fuzz `camera`: a calibration whose undistortion gave NaN (numbers past 1e6, refused by
    the loader now) or both dots on one point (fx = fy = 1 px) measured the frame as a good
    sample with a NaN displacement."""
    from dataclasses import replace

    from smactl.camera.lens import THESIS_LENS, THESIS_ROI
    from smactl.camera.marker import MarkerSettings, MarkerTracker
    from smactl.camera.synthetic import SyntheticCamera

    lens = replace(THESIS_LENS, fx=1.0, fy=1.0, k1=1e6)
    s = MarkerTracker(lens, MarkerSettings(THESIS_ROI)).measure(SyntheticCamera().frame(0.5))
    assert not s.ok and s.reason.startswith("the dots' undistorted points are 4.")
