"""The systemd unit (`smactl systemd-unit`, the shipped `data/smactl.service`): its directives,
`systemd-analyze verify` and its `security` exposure where systemd-analyze is installed, and an
ExecStart that starts this install."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from daemon_helpers import smactl
from smactl.loop.daemon.unit import DEFAULT_CONFIG, exec_start, render

SHIPPED = Path(str(resources.files("smactl") / "data" / "smactl.service"))
ANALYZE = shutil.which("systemd-analyze")


def _directives(text: str) -> dict[str, dict[str, list[str]]]:
    """Section -> key -> every value given (systemd keys repeat: DeviceAllow, ...)."""
    out: dict[str, dict[str, list[str]]] = {}
    section: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if m := re.fullmatch(r"\[(\w+)\]", line):
            section = out.setdefault(m.group(1), {})
            continue
        key, _, value = line.partition("=")
        section.setdefault(key, []).append(value)
    return out


def test_the_shipped_unit_is_the_commands_for_usr_local():
    assert SHIPPED.read_text() == render(DEFAULT_CONFIG, command="/usr/local/bin/smactl")


def test_the_units_directives():
    u = _directives(render(Path("/etc/smactl/x.toml"), command="/opt/venv/bin/smactl"))
    s = {k: v[-1] for k, v in u["Service"].items()}
    assert s["Type"] == "notify" and s["NotifyAccess"] == "main" and float(s["WatchdogSec"]) > 0
    assert s["ExecStart"] == "/opt/venv/bin/smactl run --config /etc/smactl/x.toml"
    assert s["ExecReload"] == "/bin/kill -HUP $MAINPID"
    # The socket, the latched faults and the logs in systemd's own directories.
    assert s["RuntimeDirectory"] == s["StateDirectory"] == s["LogsDirectory"] == "smactl"
    # Real time without a capability, and nothing that forbids it.
    assert int(s["LimitRTPRIO"]) >= 80 and s["LimitMEMLOCK"] == "infinity"
    assert "RestrictRealtime" not in s and s["CapabilityBoundingSet"] == ""
    # What the daemon talks to: SocketCAN, its socket, the loopback live view; the cameras.
    families = set(s["RestrictAddressFamilies"].split())
    assert {"AF_UNIX", "AF_CAN", "AF_NETLINK", "AF_INET"} <= families
    assert "char-video4linux rw" in u["Service"]["DeviceAllow"]
    assert s["DevicePolicy"] == "closed" and s["IPAddressAllow"] == "localhost"
    # SCHED_FIFO and mlockall are syscalls of @resources / @memlock: not filtered out.
    denied = " ".join(v for v in u["Service"]["SystemCallFilter"] if v.startswith("~"))
    assert "@resources" not in denied and "@memlock" not in denied
    assert u["Install"]["WantedBy"] == ["multi-user.target"]


def test_a_relative_config_is_refused():
    with pytest.raises(ValueError, match="absolute"):
        render(Path("smactl.toml"))


def test_the_command_prints_a_unit_that_starts_this_install(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("")
    r = smactl("systemd-unit", "--config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert r.stdout == render(cfg, command=exec_start())
    start = _directives(r.stdout)["Service"]["ExecStart"][0]
    argv = shlex.split(start)
    assert argv[-3:] == ["run", "--config", str(cfg)] and Path(argv[0]).is_absolute()
    version = subprocess.run([*argv[:-3], "--version"], capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.startswith("smactl "), version.stderr


def _unit_file(tmp_path: Path) -> Path:
    # systemd-analyze checks that ExecStart's program exists: this install's.
    path = tmp_path / "smactl.service"
    path.write_text(render(DEFAULT_CONFIG, command=f"{sys.executable} -m smactl.cli"))
    return path


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed")
def test_the_unit_verifies(tmp_path):
    res = subprocess.run(
        [ANALYZE, "verify", str(_unit_file(tmp_path))], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert "smactl.service" not in res.stderr, res.stderr  # no warnings about our unit


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed")
def test_the_units_exposure_is_at_most_3(tmp_path):
    unit = _unit_file(tmp_path)
    res = subprocess.run(
        [ANALYZE, "security", "--offline=true", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if "--offline" in res.stderr and "unrecognized" in res.stderr:
        pytest.skip("this systemd-analyze has no --offline (systemd < 250)")
    m = re.search(r"Overall exposure level for smactl\.service: ([\d.]+)", res.stdout)
    assert m is not None, res.stdout + res.stderr
    assert float(m.group(1)) <= 3.0, res.stdout
