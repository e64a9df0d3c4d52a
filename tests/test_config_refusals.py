"""Configs a careless user or an attacker writes: each one is refused by `smactl config check`
and `smactl run` (the real CLI, as a subprocess) with exit code 1 and a one-line reason naming
the key, never a traceback (issue 17, found 9), and nothing is driven."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

PYTHON = sys.executable

#: (name, TOML text with {logs} and {sock} to fill in, what the error must say)
BAD = [
    (
        "socket_under_sys",
        '[daemon]\nsocket = "/sys/smactl/ctl.sock"\nlog_dir = "{logs}"\n[[actuator]]\nname = "a"\n',
        "daemon.socket = '/sys/smactl/ctl.sock'",
    ),
    (
        "log_dir_of_no_user",
        '[daemon]\nsocket = "{sock}"\nlog_dir = "~nosuchuser/x"\n[[actuator]]\nname = "a"\n',
        "daemon.log_dir = '~nosuchuser/x': cannot expand '~nosuchuser'",
    ),
    (
        "array_3000_deep",
        '[daemon]\nsocket = "{sock}"\nlog_dir = "{logs}"\n[[actuator]]\nname = "a"\n'
        "mpc = " + "[" * 3000 + "]" * 3000 + "\n",
        "actuator[0].mpc: invalid TOML: arrays or inline tables nested too deeply (line 6",
    ),
    (
        "integer_of_5000_digits",
        '[daemon]\nsocket = "{sock}"\nlog_dir = "{logs}"\nlog_queue = ' + "7" * 5000 + "\n"
        '[[actuator]]\nname = "a"\n',
        "daemon.log_queue: invalid TOML: an integer of 5000 digits (at most 4300) (line 4",
    ),
]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PYTHON, "-m", "smactl.cli", *args], capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(("name", "text", "says"), BAD, ids=[b[0] for b in BAD])
def test_bad_config_is_one_line_not_a_traceback(tmp_path: Path, name: str, text: str, says: str):
    logs = tmp_path / "logs"
    sock = Path(f"/tmp/smactl-refusal-{tmp_path.name[-20:]}") / "s.sock"
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("{logs}", str(logs)).replace("{sock}", str(sock)))
    for args in (("config", "check", str(path)), ("run", "--config", str(path))):
        got = _cli(*args)
        assert got.returncode == 1, (args, got.stdout, got.stderr)
        assert "Traceback" not in got.stderr, got.stderr
        assert says in got.stderr, (args, got.stderr)
    run_error = [line for line in got.stderr.splitlines() if "error:" in line]
    assert len(run_error) == 1 and says in run_error[0], got.stderr
    assert not sock.exists() and not list(logs.glob("*.mcap"))  # nothing left behind


def test_time_and_size_keys_are_bounded(tmp_path: Path):
    """`stale_timeout_s = 1e308` was accepted (found 12): no stale check at all. It and the
    other keys that had no upper bound are refused with the key, the value and the bound."""
    path = tmp_path / "big.toml"
    path.write_text(
        '[daemon]\nexperiment = "' + "e" * 257 + '"\n'
        '[[actuator]]\nname = "a"\nstale_timeout_s = 1e308\n'
        '[[sensor]]\nname = "s"\nswitched_on_s = 1e308\n'
    )
    got = _cli("config", "check", str(path))
    assert got.returncode == 1 and "Traceback" not in got.stderr, got.stderr
    for says in (
        "actuator[0].stale_timeout_s = 1e+308: Input should be less than or equal to 10",
        "sensor[0].switched_on_s = 1e+308: Input should be less than or equal to 1000000000",
        "daemon.experiment = 'eeeee",
        "String should have at most 256 characters",
    ):
        assert says in got.stderr, got.stderr
    path.write_text(
        '[daq]\nbackend = "can"\n[daq.options]\ntimeout_s = 1e308\nmax_send_errors = 10000000\n'
        '[[actuator]]\nname = "a"\n'
    )
    got = _cli("config", "check", str(path))
    assert "daq.options.timeout_s = 1e+308: Input should be less than or equal to 10" in got.stderr
    assert "daq.options.max_send_errors = 10000000: Input should be less" in got.stderr
    path.write_text('[[actuator]]\nname = "a"\nstale_timeout_s = 10.0\n')
    assert _cli("config", "check", str(path)).returncode == 0  # the bound itself is allowed
