"""`smactl demo --out DIR` into a folder with the user's own files (issue 17, found 13): it used
to delete every `*--*.mcap` there. The real CLI as a subprocess, stopped as soon as it writes
its first log (the whole demo takes minutes): by then the folder has been cleared."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from smactl.experiments import log_name

PYTHON = sys.executable
#: The demo's first log, created when its identification starts.
FIRST = log_name("identification", "none")
#: A previous run's log of the demo, by one of the names it writes.
PREVIOUS = [FIRST, log_name("steps", "anpmpc"), log_name("steps", "pid")]


def _demo_until_first_log(out: Path, stale: bytes, timeout: float = 120.0) -> None:
    """Run `smactl demo --out OUT` until it has replaced the stale first log, then stop it."""
    proc = subprocess.Popen(
        [PYTHON, "-m", "smactl.cli", "demo", "--out", str(out), "--no-sensing", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its process group is ours to stop
    )
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end and proc.poll() is None:
            first = out / FIRST
            if first.exists() and first.read_bytes()[: len(stale)] != stale:
                break
            time.sleep(0.05)
        else:
            _, err = proc.communicate(timeout=5)
            raise AssertionError(f"the demo wrote no first log: {err.decode()}")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=30)


def test_demo_keeps_the_users_files(tmp_path: Path):
    out = tmp_path / "demo-out"
    out.mkdir()
    mine = {"mine--keep.mcap": b"my own log\n", "notes.txt": b"mine\n"}
    for name, data in mine.items():
        (out / name).write_bytes(data)
    stale = b"a previous run's log\n"
    for name in PREVIOUS:
        (out / name).write_bytes(stale)
    _demo_until_first_log(out, stale)
    for name, data in mine.items():
        assert (out / name).read_bytes() == data, name
    for name in PREVIOUS:  # the previous run's logs are gone or already written anew
        path = out / name
        assert not path.exists() or path.read_bytes()[: len(stale)] != stale, name
