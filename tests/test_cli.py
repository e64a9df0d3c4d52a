"""The `smactl` entry point as a user meets it: every command listed, each with --help."""

from pathlib import Path

import pytest

import smactl as smactl_pkg
from daemon_helpers import smactl

COMMANDS = [
    "run",
    "config",
    "set",
    "traj",
    "mode",
    "status",
    "stop",
    "identify",
    "fit",
    "replay",
    "sensor",
    "sim",
    "demo",
    "camera",
]


def test_help_lists_every_command():
    out = smactl("--help")
    assert out.returncode == 0
    for c in COMMANDS:
        assert f"    {c} " in out.stdout, c


@pytest.mark.parametrize("command", COMMANDS)
def test_each_command_has_help(command):
    out = smactl(command, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage: smactl" in out.stdout


def test_sim_with_a_missing_model_is_one_clear_line(tmp_path):
    out = smactl("sim", "steps", "--model", str(tmp_path / "nope.json"), "--quiet")
    assert out.returncode == 2
    assert out.stderr.strip().startswith("smactl: error:") and "nope.json" in out.stderr
    assert "Traceback" not in out.stderr


def test_sim_duration_cuts_the_run_and_refuses_a_bad_one(tmp_path):
    from smactl.runlog import RunData

    model = str(Path(smactl_pkg.__file__).parent / "data" / "default_model.json")
    log = tmp_path / "steps.mcap"
    out = smactl("sim", "steps", "--model", model, "--duration", "3", "--quiet", "--out", str(log))
    assert out.returncode == 0, out.stderr
    assert len(RunData.from_mcap(log).actuator("wire")) == 100  # 3 s of 30 ms periods
    bad = smactl("sim", "steps", "--model", model, "--duration", "-1", "--quiet")
    assert bad.returncode == 2 and "--duration -1.0: must be a positive" in bad.stderr
