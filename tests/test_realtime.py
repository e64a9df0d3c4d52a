"""The loop thread's real-time settings (`[daemon] realtime_priority`, `lock_memory`,
`cpu_affinity`) in a real daemon: each said got or refused (stderr, status, an event), and what
was got is what the kernel shows for the loop's thread."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from daemon_helpers import DaemonProc, sim_actuator, thin_config
from daemon_logs import events, only_log
from smactl.loop.daemon import realtime
from smactl.mcaplog import read_log


def _vm_locked_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0


def _refusals(tmp_path: Path) -> list[dict]:
    log = read_log(only_log(tmp_path / "logs"))
    return [e for e in events(log) if e["code"] == "realtime_refused"]


def test_what_is_asked_is_got_or_said_refused(tmp_path, sockdir, model_file):
    sock = sockdir / "r.sock"
    cpu = min(os.sched_getaffinity(0))
    cfg = thin_config(
        tmp_path / "c.toml",
        sock,
        tmp_path / "logs",
        sim_actuator(model_file),
        realtime_priority=10,
        lock_memory=True,
        cpu_affinity=[cpu],
    )
    d = DaemonProc(cfg, sock)
    try:
        st = d.wait_ready()
        got = {o["setting"]: o for o in st["realtime"]}
        assert set(got) == {"SCHED_FIFO 10", "memory locked", f"CPUs [{cpu}]"}, got
        pid = d.proc.pid  # the loop runs on the main thread: its id is the process's
        if got["SCHED_FIFO 10"]["got"]:
            assert os.sched_getscheduler(pid) == os.SCHED_FIFO
            assert os.sched_getparam(pid).sched_priority == 10
        if got["memory locked"]["got"]:
            assert _vm_locked_kb(pid) > 0
        if got[f"CPUs [{cpu}]"]["got"]:
            assert os.sched_getaffinity(pid) == {cpu}
        assert d.stop() == 0
    finally:
        d.kill()
    for setting, o in got.items():  # each said on stderr, a refusal with its reason
        line = realtime.Outcome(setting, o["got"], o["detail"]).line()
        assert f"smactl: real time: {line}" in d.stderr
    refused = [
        e for e in events(read_log(only_log(tmp_path / "logs"))) if e["code"] == "realtime_refused"
    ]
    assert len(refused) == sum(not o["got"] for o in got.values())


def test_a_refused_setting_is_said_and_the_loop_runs_without_it(tmp_path, sockdir, model_file):
    sock = sockdir / "n.sock"
    cfg = thin_config(
        tmp_path / "c.toml", sock, tmp_path / "logs", sim_actuator(model_file), cpu_affinity=[4095]
    )
    d = DaemonProc(cfg, sock)
    try:
        st = d.wait_ready()
        (o,) = st["realtime"]
        assert o["setting"] == "CPUs [4095]" and not o["got"] and "Invalid argument" in o["detail"]
        assert d.cli("set", "0.02").returncode == 0  # running, as without the setting
        assert d.stop() == 0
    finally:
        d.kill()
    assert "smactl: real time: CPUs [4095]: refused (Invalid argument)" in d.stderr
    (e,) = [
        e for e in events(read_log(only_log(tmp_path / "logs"))) if e["code"] == "realtime_refused"
    ]
    assert e["level"] == "warning" and "CPUs [4095]" in e["message"]


@pytest.mark.skipif(os.geteuid() != 0, reason="drops to another user: needs root")
def test_memory_is_not_locked_under_a_finite_limit_without_the_capability():
    # Locking every future page under a finite RLIMIT_MEMLOCK would make an allocation past it
    # fail mid-run: refused up front. A child that is not root, with a 64 kB limit.
    code = (
        "import os, resource; from smactl.loop.daemon import realtime; "
        "resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536)); os.setuid(65534); "
        "print(realtime.apply(None, True, None)[0].line())"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (
        "memory locked: refused (RLIMIT_MEMLOCK is 65536 bytes: locking every future page could "
        "fail an allocation mid-run; set LimitMEMLOCK=infinity or CAP_IPC_LOCK)"
    )
