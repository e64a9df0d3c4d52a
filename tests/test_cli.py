"""The `smactl` entry point as a user meets it: every command listed, each with --help; the
command table and the modules agree; the daemon's clients start without NumPy or pydantic;
distinct exit codes."""

import argparse
import importlib
import json
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import smactl as smactl_pkg
from daemon_helpers import smactl
from smactl.cli import build_parser
from smactl.cli import commands as command_modules
from smactl.cli.commands import COMMANDS as TABLE
from smactl.cli.commands.common import ExitCode

COMMANDS = list(TABLE)


def test_help_lists_every_command():
    out = smactl("--help")
    assert out.returncode == 0
    for c in COMMANDS:  # a long name has its help on the next line
        assert re.search(rf"^    {c}(\s|$)", out.stdout, re.M), c
    for code in ExitCode:  # and what each exit code means
        assert f"{int(code)} {code.name.lower()}" in out.stdout, code


def _registered(module: str) -> dict[str, str | None]:
    """The top-level commands `module` adds, with their help lines."""
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    importlib.import_module(f"smactl.cli.commands.{module}").register(sub)
    return {a.dest: a.help for a in sub._choices_actions}


def test_the_command_table_and_the_modules_agree():
    modules = {m.name for m in pkgutil.iter_modules(command_modules.__path__)}
    assert {module for module, _ in TABLE.values()} <= modules
    assert modules - {module for module, _ in TABLE.values()} == {"common"}
    for module in {module for module, _ in TABLE.values()}:
        want = {name: summary for name, (mod, summary) in TABLE.items() if mod == module}
        assert _registered(module) == want, module


def test_the_parser_imports_only_the_command_it_runs():
    full = build_parser()
    lazy = build_parser(["set", "0.02"])
    for parser in (full, lazy):  # the same listing either way
        (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        assert list(sub.choices) == COMMANDS
    args = lazy.parse_args(["set", "0.02", "--socket", "/tmp/s.sock"])
    assert args.strain == 0.02 and callable(args.func)


#: Run in a fresh interpreter: each client command against a socket with no daemon; what it
#: exited with and which heavy modules it imported.
_CLIENT = """
import json, sys
from smactl.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:
    code = e.code
heavy = [m for m in ("numpy", "pydantic", "scipy", "matplotlib", "tqdm") if m in sys.modules]
print(json.dumps({"code": code, "heavy": heavy}))
"""


@pytest.mark.parametrize(
    "args",
    [
        ["set", "0.02"],
        ["set", "--current", "0.2"],
        ["traj", "step", "--levels", "0.01,0.02", "--dwell", "1"],
        ["traj", "file", "{csv}"],
        ["mode", "pid"],
        ["pid", "--kp", "-20"],
        ["pid"],
        ["status"],
        ["stop"],
        ["clear", "w", "--reason", "checked"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_the_daemons_clients_import_neither_numpy_nor_pydantic(tmp_path, args):
    csv = tmp_path / "ref.csv"
    csv.write_text("t,value\n0,0.01\n1,0.02\n")
    argv = [a.replace("{csv}", str(csv)) for a in args] + ["--socket", str(tmp_path / "no.sock")]
    r = subprocess.run(
        [sys.executable, "-c", _CLIENT, *argv], capture_output=True, text=True, timeout=60
    )
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {"code": ExitCode.UNREACHABLE, "heavy": []}, (got, r.stderr)
    assert "no daemon running" in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_version_imports_nothing_heavy():
    r = subprocess.run(
        [sys.executable, "-c", _CLIENT, "--version"], capture_output=True, text=True, timeout=60
    )
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {"code": 0, "heavy": []} and r.stdout.startswith("smactl "), (got, r.stderr)


def test_exit_codes_are_distinct():
    assert len({int(c) for c in ExitCode}) == len(ExitCode)
    bad = smactl("set", "--bogus")  # argparse's own usage error
    assert bad.returncode == ExitCode.USAGE and "unrecognized arguments" in bad.stderr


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
