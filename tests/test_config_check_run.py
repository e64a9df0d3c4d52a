"""`smactl config check` says no exactly when `smactl run` would refuse to start (issue 17,
found 10): a seeded set of configs, each a mix of good and bad log directories, socket paths
and DAQ backends, checked, then started for real (the daemon in a thread, stopped as soon as
it runs) on a fresh copy of the same places. The check creates nothing."""

from __future__ import annotations

import os
import random
import shutil
import stat
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from daemon_helpers import make_config
from smactl.config.problems import ConfigError
from smactl.loop.daemon import Daemon, check

#: How many configs, and the seed that picks them.
N_CONFIGS = 48
SEED = 17

Place = Callable[[Path], Path]


def _existing_dir(base: Path) -> Path:
    (base / "logs").mkdir()
    return base / "logs"


def _file(base: Path) -> Path:
    (base / "plain").write_text("not a directory\n")
    return base / "plain"


def _world_writable(base: Path) -> Path:
    d = base / "ww"
    d.mkdir()
    d.chmod(0o777)
    return d


#: (name, good, where the log directory goes under a fresh base folder)
LOG_DIRS: list[tuple[str, bool, Place]] = [
    ("existing", True, _existing_dir),
    ("missing", True, lambda b: b / "new" / "logs"),
    ("a_file", False, _file),
    ("under_a_file", False, lambda b: _file(b) / "logs"),
    ("under_sys", False, lambda b: Path("/sys/smactl-test-logs")),
    ("under_proc", False, lambda b: Path("/proc/smactl-test-logs")),
]
#: (name, good, where the socket goes under a fresh base folder)
SOCKETS: list[tuple[str, bool, Place]] = [
    ("existing_dir", True, lambda b: b / "s.sock"),
    ("missing_dir", True, lambda b: b / "run" / "s.sock"),
    ("world_writable_dir", False, lambda b: _world_writable(b) / "s.sock"),
    ("a_file", False, _file),
    ("dir_is_a_file", False, lambda b: _file(b) / "s.sock"),
    ("too_long", False, lambda b: b / ("x" * 110) / "s.sock"),
    ("under_sys", False, lambda b: Path("/sys/smactl-test/s.sock")),
]
#: (name, good, backend, options given the config's index)
BACKENDS: list[tuple[str, bool, str, Callable[[int], dict[str, object]]]] = [
    ("sim", True, "sim", lambda i: {}),
    ("can_virtual", True, "can", lambda i: {"interface": "virtual", "channel": f"cc{i}"}),
    ("can_no_interface", False, "can", lambda i: {"interface": "nosuch", "channel": "x"}),
    ("can_no_channel", False, "can", lambda i: {"interface": "socketcan", "channel": "nosuch0"}),
    ("can_no_dbc", False, "can", lambda i: {"interface": "virtual", "dbc": "nosuch.dbc"}),
    ("replay_no_log", False, "replay", lambda i: {"log": "nosuch.mcap"}),
]


def configs() -> list[tuple[int, int, int]]:
    """The seeded set: indices into LOG_DIRS, SOCKETS and BACKENDS, about half of each good."""
    rng = random.Random(SEED)

    def pick(table: list) -> int:
        good = [i for i, row in enumerate(table) if row[1]]
        bad = [i for i, row in enumerate(table) if not row[1]]
        return rng.choice(good if rng.random() < 0.6 else bad)

    return [(pick(LOG_DIRS), pick(SOCKETS), pick(BACKENDS)) for _ in range(N_CONFIGS)]


@pytest.fixture
def short_tmp() -> Iterator[Path]:
    d = Path(tempfile.mkdtemp(prefix="smactl-g-", dir="/tmp"))  # AF_UNIX paths <= 107 bytes
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _write(base: Path, i: int, case: tuple[int, int, int]) -> tuple[Path, list[Path]]:
    """Make the places of `case` under `base` and write its config; (config, places)."""
    base.mkdir()
    log_dir = LOG_DIRS[case[0]][2](base)
    sock = SOCKETS[case[1]][2](base)
    _, _, backend, options = BACKENDS[case[2]]
    path = make_config(
        base / "smactl.toml",
        socket_path=sock,
        log_dir=log_dir,
        actuators=[{"name": "wire1", "mode": "pid", "setpoint": 0.02}],
        backend=backend,
        options=options(i),
        period_s=0.01,
    )
    return path, [log_dir, sock.parent]


def _snapshot(base: Path) -> list[tuple[str, int]]:
    return sorted((str(p), p.lstat().st_mode) for p in base.rglob("*"))


def _checks(path: Path) -> str | None:
    try:
        check(path)
    except ConfigError as err:
        return str(err)
    return None


def _starts(path: Path) -> tuple[bool, list[str]]:
    """Run the daemon on `path` until it runs (then stop it) or fails to start."""
    lines: list[str] = []
    running = threading.Event()

    def say(line: str) -> None:
        lines.append(line)
        if line.startswith("running"):
            running.set()

    daemon = Daemon(path, env={}, out=say, install_signals=False)
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(daemon.run()))
    thread.start()
    while thread.is_alive() and not running.wait(0.02):
        pass
    daemon.request_stop("test: started")
    thread.join(timeout=30)
    assert not thread.is_alive(), lines
    assert result == [0 if running.is_set() else 1], (result, lines)
    return running.is_set(), lines


def test_config_check_fails_exactly_when_run_cannot_start(short_tmp: Path):
    cases = configs()
    outcomes = []
    for i, case in enumerate(cases):
        # The check and the run each get the same places, made afresh.
        checked_path, _ = _write(short_tmp / f"k{i}", i, case)
        before = _snapshot(short_tmp / f"k{i}")
        refused = _checks(checked_path)
        assert _snapshot(short_tmp / f"k{i}") == before, "config check created or changed files"
        run_path, _ = _write(short_tmp / f"r{i}", i, case)
        started, lines = _starts(run_path)
        names = (LOG_DIRS[case[0]][0], SOCKETS[case[1]][0], BACKENDS[case[2]][0])
        assert (refused is None) == started, (names, refused, lines)
        outcomes.append(started)
        tables = (LOG_DIRS, SOCKETS, BACKENDS)
        assert started == all(t[k][1] for t, k in zip(tables, case, strict=True))
    assert 5 < sum(outcomes) < len(cases) - 5  # both kinds, well represented
    for leftover in (Path("/sys/smactl-test-logs"), Path("/sys/smactl-test")):
        assert not os.path.lexists(leftover)


def test_check_names_the_key_and_creates_nothing(short_tmp: Path):
    ww = _world_writable(short_tmp)
    assert stat.S_IMODE(ww.stat().st_mode) == 0o777
    path = make_config(
        short_tmp / "smactl.toml",
        socket_path=ww / "s.sock",
        log_dir=short_tmp / "a" / "b" / "logs",
        actuators=[{"name": "wire1"}],
        backend="can",
        options={"interface": "nosuch", "channel": "x"},
    )
    refused = _checks(path)
    assert refused is not None
    assert f"daemon.socket = '{ww / 's.sock'}': {ww} is world-writable" in refused
    assert "daq.options = {'interface': 'nosuch', 'channel': 'x'}: cannot open CAN bus" in refused
    assert "daemon.log_dir" not in refused and not (short_tmp / "a").exists()


def _corrupt_latch_file(base: Path) -> Path:
    d = base / "state"
    d.mkdir()
    (d / "latches.json").write_text("{not json")
    return d


#: (name, good, where the state directory goes under a fresh base folder)
STATE_DIRS: list[tuple[str, bool, Place]] = [
    ("missing", True, lambda b: b / "new" / "state"),
    ("a_file", False, _file),
    ("under_sys", False, lambda b: Path("/sys/smactl-test-state")),
    ("corrupt_latch_file", False, _corrupt_latch_file),
]


@pytest.mark.parametrize("case", STATE_DIRS, ids=[c[0] for c in STATE_DIRS])
def test_config_check_judges_the_state_dir_as_run_does(
    short_tmp: Path, case: tuple[str, bool, Place]
) -> None:
    name, good, place = case
    paths = []
    for side in ("check", "run"):
        base = short_tmp / side
        base.mkdir()
        paths.append(
            make_config(
                base / "smactl.toml",
                socket_path=base / "s.sock",
                log_dir=base / "logs",
                actuators=[{"name": "wire1", "mode": "pid", "setpoint": 0.02}],
                period_s=0.01,
                state_dir=place(base),
            )
        )
    refused = _checks(paths[0])
    started, lines = _starts(paths[1])
    assert (refused is None) == started == good, (name, refused, lines)
    if not good:
        assert refused is not None and "daemon.state_dir" in refused
    assert not os.path.lexists("/sys/smactl-test-state")
