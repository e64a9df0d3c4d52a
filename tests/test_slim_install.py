"""The core install (`pip install .`, no extras): what a headless controller runs imports none of
the extras' packages, and a command that needs a missing one says which extra brings it, in one
line, exit code 1. The packages are hidden in a fresh interpreter (`sys.modules[name] = None`
makes their import fail as a missing package's does)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import smactl as smactl_pkg
from smactl._lazy import EXTRAS
from smactl.cli.commands.common import ExitCode

#: Imports of the daemon's whole run path, and of replay and the clients.
_CORE = """
import sys
import smactl.cli.commands.daemon, smactl.cli.commands.client, smactl.cli.commands.replay
import smactl.cli.commands.export, smactl.cli.commands.identify, smactl.cli.commands.fit
import smactl.loop.daemon.process, smactl.daq.sim, smactl.daq.replay, smactl.daq.fault
import smactl.replay
print([m for m in {extras} if m in sys.modules])
"""

#: `smactl ARGS` with the extras' packages hidden; prints the exit code last.
_HIDDEN = """
import sys
for name in {extras}:
    sys.modules[name] = None
from smactl.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:
    code = e.code
print(code)
"""


def test_the_run_path_imports_no_extra():
    code = _CORE.format(extras=sorted(EXTRAS))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().replace("'", '"')) == []


def run_hidden(*args: str) -> tuple[int, str, str]:
    code = _HIDDEN.format(extras=sorted(EXTRAS))
    r = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300
    )
    lines = r.stdout.strip().splitlines()
    return int(lines[-1]), "\n".join(lines[:-1]), r.stderr


@pytest.mark.parametrize(
    ("args", "extra"),
    [
        (["predict", "{model}", "{log}", "--out", "{tmp}/p.mcap"], "plots"),
        (["export", "{log}", "--parquet", "{tmp}/t"], "parquet"),
    ],
    ids=["predict", "export"],
)
def test_a_missing_extra_is_one_line_naming_it(tmp_path, args, extra):
    log = Path(__file__).parent / "data" / "pre-reshape" / "steps--anpmpc.mcap"
    model = Path(smactl_pkg.__file__).parent / "data" / "default_model.json"
    argv = [
        a.replace("{tmp}", str(tmp_path)).replace("{log}", str(log)).replace("{model}", str(model))
        for a in args
    ]
    code, _, err = run_hidden(*argv)
    assert code == ExitCode.FAILED, err
    assert f"pip install 'smactl[{extra}]'" in err and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_the_core_runs_the_clients_and_config_check(tmp_path):
    example = Path(smactl_pkg.__file__).parent / "data" / "smactl.example.toml"
    code, _, err = run_hidden("set", "0.02", "--socket", str(tmp_path / "none.sock"))
    assert code == ExitCode.UNREACHABLE and "no daemon running" in err, err
    code, out, err = run_hidden("--version")
    assert code == 0 and out.startswith("smactl "), err
    code, out, err = run_hidden("config", "check", str(example))
    assert code == 0 and ": ok (backend sim" in out, err
