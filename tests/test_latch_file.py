"""The latched faults' state file and its writer thread (smactl.loop.daemon.latches): the newest
state is what the file holds, a write never holds the caller, a failed write comes back as a
message, and `close` writes what was queued."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.loop.daemon import latches
from smactl.runner.latch import Latch


def _latch(code: str, t: float = 1.0) -> Latch:
    return Latch(code=code, detail=f"{code} seen", t=t, wall_time_s=1.7e9)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from(["sensor_stale", "over_temperature", "none"]), min_size=1))
def test_the_file_holds_the_last_state_submitted(
    tmp_path_factory: pytest.TempPathFactory, codes: list[str]
) -> None:
    path = tmp_path_factory.mktemp("state") / latches.FILE_NAME
    w = latches.LatchWriter(path)
    states = [{} if c == "none" else {"wire1": _latch(c, t=i)} for i, c in enumerate(codes)]
    for s in states:
        w.submit(s)
    assert w.close()
    assert latches.load(path) == states[-1]
    assert w.failures() == []
    assert oct(path.stat().st_mode & 0o777) == oct(0o640)


def test_submit_does_not_wait_for_a_slow_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A disk whose fsync takes 0.3 s (as the soak saw): the caller returns at once."""
    release = threading.Event()
    real_fsync = os.fsync

    def slow_fsync(fd: int) -> None:
        release.wait(5.0)
        real_fsync(fd)

    monkeypatch.setattr(latches.os, "fsync", slow_fsync)
    path = tmp_path / latches.FILE_NAME
    w = latches.LatchWriter(path)
    t0 = time.perf_counter()
    w.submit({"wire1": _latch("sensor_stale")})
    w.submit({"wire1": _latch("over_temperature")})
    took = time.perf_counter() - t0
    assert not path.exists()  # still in the (held) fsync
    release.set()
    assert w.close()
    assert latches.load(path)["wire1"].code == "over_temperature"
    assert took < 1.0  # bounded far below the held fsync (5 s), not a timing claim


def test_a_failed_write_comes_back_as_a_message(tmp_path: Path) -> None:
    path = tmp_path / latches.FILE_NAME
    path.mkdir()  # the rename over a directory fails
    w = latches.LatchWriter(path)
    w.submit({"wire1": _latch("sensor_stale")})
    assert w.close()
    (msg,) = w.failures()
    assert "cannot save the latched faults" in msg and str(path) in msg
    assert w.failures() == []  # said once
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file removed
