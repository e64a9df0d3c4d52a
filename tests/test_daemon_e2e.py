"""`smactl run` end to end: the daemon as a real subprocess on the simulated wire, driven by the
real CLI and a real socket client, its MCAP log read back afterwards.

The helpers (`make_config`, `DaemonProc`, `NotifyListener`) are in `daemon_helpers`, the log
checks in `daemon_logs`, the fixtures (`model_file`, `sockdir`) in `conftest.py`: the other
`test_daemon_*` modules share them.
"""

from __future__ import annotations

import errno
import itertools
import json
import math
import os
import select
import shutil
import signal
import socket
import stat
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

from daemon_helpers import (
    PYTHON,
    DaemonProc,
    NotifyListener,
    make_config,
    sim_actuator,
    smactl,
    thin_config,
)
from daemon_logs import attachments, events, only_log, validate_all
from smactl.control import ControlClient
from smactl.mcaplog import read_log

# -- the tests --------------------------------------------------------------------------------


def test_set_track_mode_reload_and_stop_through_the_cli(tmp_path, sockdir, model_file):
    """The issue's main scenario, one daemon: track a strain set with the CLI, refuse bad
    requests, change mode, reload a good then a bad config, SIGTERM; then the whole log."""
    sock, logs = sockdir / "smactl.sock", tmp_path / "logs"
    cfg_path = tmp_path / "smactl.toml"
    period = 0.03

    def write(**act: Any) -> None:
        thin_config(cfg_path, sock, logs, sim_actuator(model_file, **act), period_s=period)

    write()
    d = DaemonProc(cfg_path, sock)
    try:
        st = d.wait_ready()
        assert st["actuators"]["wire1"]["mode"] == "pid"
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
        d.wait_until(2.5)

        # set a strain with the CLI; refusals change nothing
        t_asked = d.status()["t"]
        r = d.cli("set", "0.02")
        assert r.returncode == 0 and "queued" in r.stdout, r.stderr
        # The second snapshot published after the CLI returned comes from a period that
        # drained the queued request (the first may be of the period it arrived in; a snapshot
        # is published every STATUS_EVERY_S, so `status` alone can lag the loop).
        t_set = d.status()["t"]
        for _ in range(2):
            t_set = d.wait_until(t_set + 1e-6)["t"]
        for args, why in [
            (("set", "0.07"), "outside the configured range [0, 0.05]"),
            (("set", "0.02", "--actuator", "nope"), "unknown actuator 'nope'"),
            (
                ("traj", "sine", "--offset", "0.04", "--amplitude", "0.02", "--freq", "0.1"),
                "outside the configured range",
            ),
        ]:
            r = d.cli(*args)
            assert r.returncode == 4 and why in r.stderr, (args, r.stderr)  # refused
            assert r.stderr.count("\n") == 1  # one line
        with ControlClient(sock) as c:
            bad = c.call({"cmd": "set", "strain": "0.02"})
            assert not bad["ok"] and "strain" in bad["reason"]
        st = d.wait_until(t_set + 3.0)
        a = st["actuators"]["wire1"]
        assert a["setpoint"] == 0.02 and a["fault"] == "none"

        # change mode
        r = d.cli("mode", "mpc")
        assert r.returncode == 0, r.stderr
        t_mode = d.status()["t"]
        d.wait_until(t_mode + 1.0)
        assert d.status()["actuators"]["wire1"]["mode"] == "mpc"

        # a wider setpoint is accepted now, refused after a good reload narrows the range
        assert d.cli("set", "0.045").returncode == 0
        d.wait_until(d.status()["t"] + 0.2)
        write(strain_max=0.04, u_max_a=0.45)
        d.send(signal.SIGHUP)
        end = time.monotonic() + 30
        while d.status()["reload"]["count"] < 1:
            assert time.monotonic() < end
            time.sleep(0.05)
        rl = d.status()["reload"]
        assert rl["ok"] is True and "rebuilt: wire1" in rl["message"]
        r = d.cli("set", "0.045")
        assert r.returncode == 4 and "[0, 0.04]" in r.stderr
        assert d.cli("set", "0.02").returncode == 0

        # a bad file (u_max_a above the 6.5 A bound) keeps the old (reloaded) config, says why
        cfg_path.write_text(cfg_path.read_text().replace("u_max_a = 0.45", "u_max_a = 7.0"))
        d.send(signal.SIGHUP)
        while d.status()["reload"]["count"] < 2:
            assert time.monotonic() < end
            time.sleep(0.05)
        rl = d.status()["reload"]
        assert (
            rl["ok"] is False
            and "u_max_a" in rl["message"]
            and "old config kept" in (rl["message"])
        )
        assert d.cli("set", "0.045").returncode == 4  # still the reloaded range
        assert d.cli("set", "0.03").returncode == 0
        d.wait_until(d.status()["t"] + 0.3)
        t_term = d.status()["t"]
        assert d.stop() == 0
    finally:
        d.kill()
    assert "stopped:" in d.stderr

    path = only_log(logs)
    log = read_log(path)
    assert log.complete, log.error
    validate_all(log)
    assert log.metadata["run"]["backend"] == "sim"
    assert log.metadata["run"]["smactl_version"]
    topics = {m.topic for m in log.messages}
    assert {"/sma/wire1/state", "/sma/wire1/control", "/loop", "/events", "/commands"} <= topics

    # the config and the model as attachments: at the start, and again after the good reload
    # (the controller was rebuilt); the bad reload attached nothing
    att = attachments(path)
    names = [n for n, _ in att]
    assert names.count("config.toml") == 2 and names.count("model/wire1.json") == 2
    assert b"u_max_a = 0.45" in att[names.index("config.toml", 1)][1]
    assert att[names.index("model/wire1.json")][1] == model_file.read_bytes()

    state = log.topic("/sma/wire1/state")
    control = log.topic("/sma/wire1/control")
    assert len(state) == len(control) == len(log.topic("/loop"))
    for key in (
        "t",
        "current_a",
        "voltage_v",
        "resistance_ohm",
        "strain",
        "temperature_c",
        "strain_pred",
        "setpoint",
        "mode",
        "strain_true",
        "temperature_true_c",
    ):
        assert key in state[10], key
    for key in (
        "t",
        "command_a",
        "mpc_cost",
        "mpc_iterations",
        "solve_us",
        "ekf_innovation",
        "ekf_p_trace",
    ):
        assert key in control[10], key
    for rec in log.topic("/loop"):
        assert set(rec) >= {"t", "period_us", "lateness_us", "overrun", "step_us"}

    # tracked: after the set, the error shrinks and the last second sits near 0.02
    first = next(i for i, s in enumerate(state) if s["setpoint"] == 0.02)
    t0 = state[first]["t"]
    # applied between the status before the CLI call and the second snapshot after it (a
    # bound that holds however long or short the CLI takes to start)
    assert t_asked <= t0 <= t_set + 1e-9, (t_asked, t0, t_set)
    before_mode = [s for s in state if t0 <= s["t"] and s["mode"] == "pid"]
    err0 = abs(before_mode[0]["strain"] - 0.02)
    tail = [s["strain_true"] for s in before_mode if s["t"] > before_mode[-1]["t"] - 1.0]
    assert err0 > 0.005
    assert abs(sum(tail) / len(tail) - 0.02) < 0.003, (err0, tail[-5:])
    # mode change seen in the log and the events
    assert any(s["mode"] == "mpc" for s in state)
    assert events(log, "mode_changed", "wire1")[0]["message"] == "mode pid -> mpc"
    # refused requests never reached the loop
    assert max(s["setpoint"] for s in state if s["setpoint"] is not None) <= 0.045
    assert 0.07 not in {s["setpoint"] for s in state}

    # every request, accepted or refused, on /commands with its reason
    cmds = log.topic("/commands")
    refused = [c for c in cmds if not c["accepted"]]
    assert {c["cmd"] for c in cmds} >= {"set", "mode", "status"}
    assert any('"strain": 0.07' in c["request"] and "outside" in c["reason"] for c in refused)
    assert any("nope" in c["request"] and "unknown actuator" in c["reason"] for c in refused)
    assert any('"0.02"' in c["request"] for c in refused)
    assert any("[0, 0.04]" in c["reason"] for c in refused)
    assert all(c["reason"] is None for c in cmds if c["accepted"])

    # reloads, the reference the new range cleared, the stop
    assert len(events(log, "config_reloaded")) == 1
    (failed,) = events(log, "reload_failed")
    assert "u_max_a" in failed["message"] and "old config kept" in failed["message"]
    (cleared,) = events(log, "reference_cleared", "wire1")
    assert "0.045" in cleared["message"]
    (stopping,) = events(log, "stopping")
    assert "SIGTERM" in stopping["message"]
    # SIGTERM: every current to zero within one period (measured from here, on the wall clock,
    # and by the daemon from its signal handler), in the last period logged
    assert 0.0 <= stopping["wall_time_s"] - d.stop_sent <= 0.03, stopping
    assert 0.0 <= stopping["latency_s"] <= stopping["wall_time_s"] - d.stop_sent
    assert control[-1]["command_a"] == 0.0 and control[-2]["command_a"] > 0.0
    assert state[-1]["t"] == stopping["t"] and state[-1]["t"] >= t_term
    assert events(log, "stopped")


def test_sigkill_loses_at_most_the_last_second(tmp_path, sockdir, model_file):
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    cfg = thin_config(
        tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=0.02, log_flush_s=0.5
    )
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        d.wait_until(2.5)
        assert d.cli("set", "0.025").returncode == 0
        st = d.wait_until(d.status()["t"] + 1.5)  # the set is older than the last second
        t_alive = st["t"]
        d.proc.kill()
        d.proc.wait(timeout=10)
    finally:
        d.kill()
    assert d.proc.returncode == -signal.SIGKILL
    log = read_log(only_log(logs))
    assert not log.complete  # no summary, no footer: cut short
    validate_all(log)
    last = max(m["t"] for m in log.topic("/loop"))
    assert last >= t_alive - 1.0, (last, t_alive)
    assert {"config.toml", "model/wire1.json"} <= set(log.attachments)
    assert any(c["cmd"] == "set" and c["accepted"] for c in log.topic("/commands"))
    # the socket file is left behind by a killed daemon; the next one replaces it (stale)
    assert sock.exists()
    d2 = DaemonProc(cfg, sock)
    try:
        d2.wait_ready()
        assert d2.stop() == 0
    finally:
        d2.kill()


def test_systemd_notify_protocol(tmp_path, sockdir, model_file):
    """READY=1 once the loop runs, WATCHDOG=1 while healthy, STATUS= lines, RELOADING=1 and
    READY=1 around a reload (good and bad), STOPPING=1 on SIGTERM: on a real NOTIFY_SOCKET."""
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    cfg_path = tmp_path / "c.toml"

    def write(**kw: Any) -> None:
        thin_config(cfg_path, sock, logs, sim_actuator(model_file, **kw), period_s=0.03)

    write()
    listener = NotifyListener(sockdir / "notify")
    d = DaemonProc(
        cfg_path, sock, env={"NOTIFY_SOCKET": str(listener.path), "WATCHDOG_USEC": "200000"}
    )
    try:
        i_ready = listener.wait_for("READY=1")
        st = d.wait_ready()
        assert st["loop"]["periods"] >= 1
        assert listener.lines()[0].startswith("STATUS=starting")
        assert "STATUS=wire1: pid sp 0.0300" in listener.lines()[i_ready]
        time.sleep(1.5)
        kicks = [t for t, m in listener.messages if m == "WATCHDOG=1"]
        assert len(kicks) >= 8  # every 0.1 s (half of WATCHDOG_USEC)
        gaps = [b - a for a, b in itertools.pairwise(kicks)]
        assert max(gaps) < 0.5

        write(temp_max_c=110.0)
        n = len(listener.messages)
        d.send(signal.SIGHUP)
        i = listener.wait_for("RELOADING=1", after=n)
        assert "MONOTONIC_USEC=" in listener.lines()[i]
        j = listener.wait_for("READY=1", after=i)
        assert "STATUS=reloaded" in listener.lines()[j]

        cfg_path.write_text("this is not toml [")
        n = len(listener.messages)
        d.send(signal.SIGHUP)
        i = listener.wait_for("RELOADING=1", after=n)
        j = listener.wait_for("READY=1", after=i)
        assert "reload refused (1 problem(s)); old config kept" in listener.lines()[j]
        assert d.status()["healthy"]

        n = len(listener.messages)
        assert d.stop() == 0
        i = listener.wait_for("STOPPING=1", after=n)
        assert "currents to zero" in listener.lines()[i]
    finally:
        d.kill()
        listener.close()


def _connect_as(uid: int, gid: int, path: Path) -> int:
    """In a forked child running as uid/gid: connect and ask for status. Exit status 0 =
    served, 13 = EACCES, 1 = anything else."""
    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            os.setgroups([])
            os.setgid(gid)
            os.setuid(uid)
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(5)
            try:
                s.connect(str(path))
                s.sendall(b'{"id": 1, "cmd": "status"}\n')
                reply = json.loads(s.makefile().readline())
                code = 0 if reply["ok"] else 1
            except PermissionError as err:
                code = 13 if err.errno == errno.EACCES else 1
        except BaseException:
            code = 1
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run a client as another user")
def test_socket_refuses_other_users_and_bad_requests(tmp_path, sockdir, model_file):
    os.chmod(sockdir, 0o755)  # the directory lets anyone through: the socket's mode decides
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    cfg = thin_config(tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=0.03)
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        st = os.stat(sock)
        assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o660
        nobody = 65534
        assert _connect_as(nobody, nobody, sock) == 13  # other user, other group: refused
        assert _connect_as(nobody, st.st_gid, sock) == 0  # the socket's group: served
        assert _connect_as(0, 0, sock) == 0

        bad_lines = [
            b"this is not json\n",
            b"[1, 2]\n",
            b'{"cmd": "explode"}\n',
            b'{"cmd": "set", "strain": 0.02, "bogus": 1}\n',
            b'{"cmd": "set", "strain": NaN}\n',
            b'{"cmd": "set", "actuator": "ghost", "strain": 0.02}\n',
            b'{"cmd": "mode", "mode": "turbo"}\n',
            b'{"cmd": "set", "strain": -0.5}\n',
            b'{"id": {"x": 1}, "cmd": "status"}\n',
            b"\xff\xfe\n",
        ]
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(5)
        s.connect(str(sock))
        f = s.makefile("rb")
        reasons = []
        for line in bad_lines:
            s.sendall(line)
            reply = json.loads(f.readline())
            assert reply["ok"] is False and reply["reason"], line
            reasons.append(reply["reason"])
        s.sendall(b'{"cmd": "set", "strain": ' + b"1" * 70000 + b"}\n")
        reply = json.loads(f.readline())
        assert not reply["ok"] and "larger than 65536 bytes" in reply["reason"]
        assert f.readline() == b""  # and the connection is closed
        s.close()
        st = d.wait_until(d.status()["t"] + 0.2)
        assert (
            st["actuators"]["wire1"]["setpoint"] == 0.03
            and st["actuators"]["wire1"]["mode"] == "pid"
        )
        assert d.stop() == 0
    finally:
        d.kill()
    assert "unknown actuator 'ghost'" in reasons[5]
    assert "unknown mode 'turbo'" in reasons[6]
    log = read_log(only_log(logs))
    cmds = log.topic("/commands")
    refused = [c for c in cmds if not c["accepted"]]
    assert len(refused) == len(bad_lines) + 1
    assert all(c["reason"] for c in refused)
    assert {s["setpoint"] for s in log.topic("/sma/wire1/state")[:-1]} == {0.03}


def test_example_config_runs_as_it_is(tmp_path):
    """`smactl run --config <the shipped example>`: with only the runtime paths moved (the
    socket and the logs default to $RUNTIME_DIRECTORY and $LOGS_DIRECTORY)."""
    import smactl

    example = Path(smactl.__file__).parent / "data" / "smactl.example.toml"
    run_dir = Path(tempfile.mkdtemp(prefix="smactl-x-", dir="/tmp"))
    try:
        env = {"RUNTIME_DIRECTORY": str(run_dir), "LOGS_DIRECTORY": str(tmp_path / "logs")}
        d = DaemonProc(example, run_dir / "smactl.sock", env=env)
        try:
            st = d.wait_ready()
            assert st["backend"] == "sim" and st["actuators"]["wire1"]["setpoint"] == 0.02
            d.wait_until(1.0)
            r = d.cli("status")
            assert r.returncode == 0 and "wire1" in r.stdout and "healthy" in r.stdout
            assert d.stop(signal.SIGINT) == 0
        finally:
            d.kill()
        log = read_log(only_log(tmp_path / "logs"))
        assert log.complete
        model = json.loads(log.attachments["model/wire1.json"])
        assert model["format"] == "smactl-model"
        assert log.attachments["config.toml"] == example.read_bytes()
        assert math.isfinite(log.topic("/sma/wire1/state")[-2]["strain"])
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)


def _watch(sock: Path, stderr: int) -> subprocess.Popen:
    """`smactl status --watch 0.2` as a person starts it (its stack on SIGABRT)."""
    return subprocess.Popen(
        [PYTHON, "-m", "smactl.cli", "status", "--watch", "0.2", "--socket", str(sock)],
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},
    )


def _lines_until(proc: subprocess.Popen, done, timeout: float) -> str:
    """What `proc` wrote to stdout, line by line, until `done(text so far)`; fails on its
    exit or after `timeout` s."""
    text, deadline = "", time.monotonic() + timeout
    while not done(text):
        assert time.monotonic() < deadline, f"after {timeout} s: {text!r}"
        ready, _, _ = select.select([proc.stdout], [], [], 1.0)
        if ready:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, f"exited {proc.poll()}: {text!r}"
            text += line
    return text


def _interrupt(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[str, str]:
    """Ctrl-C as a person gives it: SIGINT, and again every 2 s until `proc` exits (twice in
    CI under xdist a first SIGINT went unanswered for 30 s, never reproduced alone or under load;
    the watch must still end on Ctrl-C, which is what this checks). Its remaining output."""
    end = time.monotonic() + timeout
    while True:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.communicate(timeout=2.0)
        except subprocess.TimeoutExpired:
            if time.monotonic() < end:
                continue
        proc.send_signal(signal.SIGABRT)  # PYTHONFAULTHANDLER: every thread's stack to stderr
        err = proc.communicate()[1]
        raise AssertionError(f"status --watch ignored SIGINT for {timeout} s: {err}")


def test_run_unpaced_runs_a_simulated_wire_back_to_back(tmp_path, sockdir, model_file):
    # `smactl run --unpaced`: the periods run back to back (less wall time between two period
    # starts than the period), on a clock that moves a period per period, so the reading checks
    # see fresh readings and the wire is driven to its setpoint as paced, only sooner.
    sock, logs = sockdir / "u.sock", tmp_path / "logs"
    period = 0.03
    cfg = thin_config(tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=period)
    argv = [PYTHON, "-m", "smactl.cli", "run", "--unpaced", "--config", str(cfg)]
    d = DaemonProc(cfg, sock, argv=argv)
    try:
        d.wait_ready()
        assert d.cli("set", "0.02").returncode == 0
        st = d.wait_until(d.status()["t"] + 40.0)
        a = st["actuators"]["wire1"]
        assert a["fault"] == "none" and abs(a["strain"] - 0.02) < 2e-3, a
        assert d.stop() == 0
    finally:
        d.kill()
    assert "(unpaced: as fast as the CPU allows)" in d.stderr
    log = read_log(only_log(logs))
    loop = log.topic("/loop")
    gaps = sorted(m["period_us"] for m in loop[1:])
    assert gaps[len(gaps) // 2] < 0.5 * period * 1e6, gaps[len(gaps) // 2]  # back to back
    assert all(m["lateness_us"] == 0.0 and not m["overrun"] and m["skipped"] == 0 for m in loop)
    ts = [m["t"] for m in log.topic("/sma/wire1/state")]
    assert all(abs(b - a - period) < 1e-9 for a, b in itertools.pairwise(ts))
    assert not [e for e in events(log) if e["level"] != "info"], events(log)


def test_run_unpaced_is_refused_on_hardware(tmp_path, sockdir, model_file):
    sock = sockdir / "h.sock"
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        backend="can",
        options={"interface": "virtual", "channel": f"unpaced-{os.getpid()}"},
        actuators=[sim_actuator(model_file)],
    )
    r = smactl("run", "--unpaced", "--config", str(cfg))
    assert r.returncode == 1 and "is hardware, which runs in real time only" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_status_watch_rides_through_a_daemon_restart(tmp_path, sockdir, model_file):
    # A person watching the daemon while it is restarted: the watch says once that it is gone,
    # keeps trying, and shows the new daemon (its new pid) once it answers; Ctrl-C ends it (0).
    sock, logs = sockdir / "w.sock", tmp_path / "logs"
    cfg = thin_config(tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=0.03)
    first, second = DaemonProc(cfg, sock), None
    watch = None
    try:
        first.wait_ready()
        watch = _watch(sock, stderr=subprocess.STDOUT)
        seen = _lines_until(watch, lambda t: f"smactl pid {first.proc.pid}," in t, timeout=60)
        assert first.stop() == 0
        seen += _lines_until(watch, lambda t: "retrying every 0.2 s" in t, timeout=30)
        second = DaemonProc(cfg, sock)
        second.wait_ready()
        back = _lines_until(watch, lambda t: f"smactl pid {second.proc.pid}," in t, timeout=60)
        out, _ = _interrupt(watch)
        assert watch.returncode == 0, out
        assert "the daemon answers again" in back
        assert (seen + back).count("retrying") == 1, seen + back  # said once per outage
    finally:
        for proc in (first, second):
            if proc is not None:
                proc.kill()
        if watch is not None and watch.poll() is None:
            watch.kill()


def test_trajectories_and_watch_through_the_cli(tmp_path, sockdir, model_file):
    sock, logs = sockdir / "s.sock", tmp_path / "logs"
    period = 0.03
    cfg = thin_config(tmp_path / "c.toml", sock, logs, sim_actuator(model_file), period_s=period)
    csv = tmp_path / "ramp.csv"
    csv.write_text("# t, strain\nt,value\n0,0.02\n1.0,0.03\n")
    d = DaemonProc(cfg, sock)
    try:
        d.wait_ready()
        r = d.cli("traj", "step", "--levels", "0.01,2.5%,0.04", "--dwell", "0.3")
        assert r.returncode == 0, r.stderr
        d.wait_until(d.status()["t"] + 1.2)
        assert d.cli("traj", "file", str(csv)).returncode == 0
        st = d.wait_until(d.status()["t"] + 1.5)
        assert st["actuators"]["wire1"]["trajectory"]["kind"] == "table"
        assert d.cli("mode", "open-loop").returncode == 0
        r = d.cli(
            "traj",
            "sine",
            "--quantity",
            "current",
            "--offset",
            "0.3",
            "--amplitude",
            "0.1",
            "--freq",
            "1",
        )
        assert r.returncode == 0, r.stderr
        d.wait_until(d.status()["t"] + 1.5)
        watch = _watch(sock, stderr=subprocess.PIPE)
        # Interrupt it once it has refreshed twice (not after a fixed time: on a loaded
        # machine its start alone can take seconds, and SIGINT during imports is not Ctrl-C).
        seen = _lines_until(watch, lambda text: text.count("open-loop") >= 2, timeout=60)
        out, err = _interrupt(watch)
        out = seen + out
        assert watch.returncode == 0, err
        assert out.count("open-loop") >= 2 and "traj sine" in out
        assert d.stop() == 0
    finally:
        d.kill()
    log = read_log(only_log(logs))
    state = log.topic("/sma/wire1/state")
    control = log.topic("/sma/wire1/control")
    sp = [s["setpoint"] for s in state]
    # the steps, in order, each level held 0.3 s of the loop's time from the period the
    # trajectory began: the level changes in the first period at or after each 0.3 s (judged in
    # loop time, not in periods counted: on a loaded machine a late period skips deadlines)
    i0 = sp.index(0.01)
    t0 = state[i0]["t"]
    for n, level in enumerate((0.025, 0.04), start=1):
        j = sp.index(level, i0)
        assert set(sp[i0:j]) <= {0.01, 0.025}
        edge = t0 + 0.3 * n  # +- rounding: the loop's t is a sum of periods
        assert state[j - 1]["t"] < edge + 1e-6 and state[j]["t"] > edge - 1e-6, (n, edge)
    # the file: a ramp 0.02 -> 0.03 over 1 s, then held
    ramp = [
        s
        for s in state
        if s["mode"] == "pid"
        and s["setpoint"] is not None
        and 0.02 <= s["setpoint"] <= 0.03
        and s["t"] > state[i0]["t"] + 0.9
    ]
    values = [s["setpoint"] for s in ramp]
    assert values[0] == pytest.approx(0.02, abs=1e-3) and values[-1] == 0.03
    assert all(b >= a for a, b in itertools.pairwise(values))
    rising = [s for s in ramp if s["setpoint"] < 0.03]
    slope = (rising[-1]["setpoint"] - rising[0]["setpoint"]) / (rising[-1]["t"] - rising[0]["t"])
    assert slope == pytest.approx(0.01, rel=0.05)
    # the current sine in open loop: the command is the trajectory
    ol = [
        c["command_a"]
        for s, c in zip(state, control, strict=True)
        if s["mode"] == "open-loop" and c["command_a"] > 0
    ]
    assert len(ol) > 30
    assert max(ol) == pytest.approx(0.4, abs=2e-3) and min(ol) == pytest.approx(0.2, abs=2e-3)
    assert [e["message"] for e in events(log, "mode_changed")] == ["mode pid -> open-loop"]
