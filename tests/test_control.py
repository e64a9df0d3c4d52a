"""The control socket: a real Unix socket, real clients, the server thread, the command queue."""

import json
import os
import re
import shutil
import socket
import stat
import tempfile
import threading
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abuse import Abusers
from smactl.config.load import validate_config
from smactl.loop.control import (
    MAX_CLIENTS,
    MAX_REQUEST_BYTES,
    ControlClient,
    ControlError,
    ControlServer,
    ModeCommand,
    PidCommand,
    RefusedError,
    ReloadCommand,
    SetCommand,
    StopCommand,
    TrajCommand,
)
from smactl.loop.trajectory import Sine
from smactl.mcaplog import validate_message

ENV = {"RUNTIME_DIRECTORY": "/nonexistent", "LOGS_DIRECTORY": "/nonexistent"}


def config(actuators=("left", "right")):
    return validate_config(
        {
            "actuator": [
                {"name": n, "strain_min": 0.0, "strain_max": 0.04, "u_min_a": 0.15, "u_max_a": 0.5}
                for n in actuators
            ]
        },
        env=ENV,
    )


@pytest.fixture
def sockdir():
    d = Path(tempfile.mkdtemp(prefix="smactl-", dir="/tmp"))  # short: AF_UNIX paths <= 107 B
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def server(sockdir):
    records = []
    srv = ControlServer(config(), sockdir / "smactl.sock", on_request=records.append).start()
    srv.records = records
    yield srv
    srv.stop()


def raw(path: Path) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(3)
    s.connect(str(path))
    return s


def readline(s: socket.socket) -> dict:
    buf = b""
    while not buf.endswith(b"\n"):
        chunk = s.recv(65536)
        assert chunk, "connection closed before a reply"
        buf += chunk
    return json.loads(buf)


def wait_for(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_socket_is_owner_and_group_only_and_removed_on_stop(sockdir):
    path = sockdir / "smactl.sock"
    srv = ControlServer(config(), path).start()
    st_ = path.lstat()
    assert stat.S_ISSOCK(st_.st_mode) and stat.S_IMODE(st_.st_mode) == 0o660
    assert not list(sockdir.glob(".*tmp"))  # the temporary name is gone
    srv.stop()
    assert not path.exists()
    srv.stop()  # twice is fine


def test_accepted_commands_reach_the_queue(server):
    with ControlClient(server.path) as c:
        assert c.set(0.02, actuator="left") == {"queued": "set", "actuator": "left"}
        c.set(actuator="right", current_a=0.3)
        c.mode("pid", actuator="right")
        c.traj("sine", actuator="left", offset=0.02, amplitude=0.01, freq_hz=0.05)
        c.traj("ramp", actuator="right", quantity="current", start=0.2, end=0.4, duration_s=10)
        c.stop()
        c.stop(actuator="left", exit=True)
        c.reload()
        assert c.pid("left", kp=-20, td=0) == {"queued": "pid", "actuator": "left"}
    cmds = server.drain()
    assert [type(x) for x in cmds] == [
        SetCommand,
        SetCommand,
        ModeCommand,
        TrajCommand,
        TrajCommand,
        StopCommand,
        StopCommand,
        ReloadCommand,
        PidCommand,
    ]
    assert (cmds[0].actuator, cmds[0].strain, cmds[0].current_a) == ("left", 0.02, None)
    assert (cmds[1].actuator, cmds[1].current_a) == ("right", 0.3)
    assert cmds[2].mode == "pid"
    assert cmds[3].trajectory == Sine(0.02, 0.01, 0.05) and cmds[3].quantity == "strain"
    assert cmds[4].quantity == "current" and cmds[4].trajectory.bounds() == (0.2, 0.4)
    assert cmds[5].actuator is None and not cmds[5].exit
    assert cmds[6].actuator == "left" and cmds[6].exit
    assert (cmds[8].actuator, cmds[8].gains) == ("left", {"kp": -20.0, "td": 0.0})
    assert server.drain() == []
    assert all(r.accepted for r in server.records) and len(server.records) == 9


REFUSALS = [
    (
        {"cmd": "set", "actuator": "left", "strain": 0.05},
        "strain: 0.05 is outside the configured range [0, 0.04] of 'left'",
    ),
    ({"cmd": "set", "actuator": "left", "strain": -0.01}, "outside the configured range"),
    (
        {"cmd": "set", "actuator": "left", "current_a": 0.6},
        "current_a: 0.6 A is outside the configured range [0.15, 0.5] A of 'left'",
    ),
    (
        {"cmd": "set", "actuator": "nobody", "strain": 0.01},
        "actuator: unknown actuator 'nobody' (configured: left, right)",
    ),
    (
        {"cmd": "set", "strain": 0.01},
        "actuator: required when several are configured (left, right)",
    ),
    ({"cmd": "set", "actuator": "left"}, "set: give exactly one of strain and current_a"),
    (
        {"cmd": "set", "actuator": "left", "strain": "0.01"},
        "strain: Input should be a valid number",
    ),
    ({"cmd": "set", "actuator": "left", "strain": 0.01, "speed": 2}, "speed: unknown key"),
    (
        {"cmd": "mode", "actuator": "left", "mode": "bang-bang"},
        "mode: unknown mode 'bang-bang' (known: mpc, pid, open-loop)",
    ),
    (
        {
            "cmd": "traj",
            "actuator": "left",
            "kind": "sine",
            "offset": 0.03,
            "amplitude": 0.02,
            "freq_hz": 0.1,
        },
        "traj: its strain spans [0.01, 0.05], outside the configured range",
    ),
    ({"cmd": "traj", "actuator": "left", "kind": "zigzag"}, "kind: must be one of step, sine"),
    ({"cmd": "traj", "actuator": "left", "kind": "step", "levels": [0.01]}, "dwell_s: required"),
    (
        {
            "cmd": "traj",
            "actuator": "left",
            "quantity": "current",
            "kind": "step",
            "levels": [0.1],
            "dwell_s": 1,
        },
        "traj: its current spans [0.1, 0.1] A, outside",
    ),
    (
        {"cmd": "fly"},
        "cmd: unknown command 'fly' (known: set, traj, mode, pid, status, stop, reload, clear)",
    ),
    ({"cmd": "pid", "actuator": "left"}, "pid: give at least one gain (kp, ti, td, n_filter, tt)"),
    ({"cmd": "pid", "actuator": "left", "ti": -1}, "pid.ti must be finite and > 0, got -1"),
    ({"cmd": "pid", "actuator": "left", "tt": 0.0}, "pid.tt must be finite and > 0, got 0"),
    ({"cmd": "pid", "actuator": "left", "kp": "-3"}, "kp: Input should be a valid number"),
    ({"cmd": "pid", "actuator": "left", "kp": -3, "u_max": 2}, "u_max: unknown key"),
    ({"cmd": "pid", "kp": -3}, "actuator: required when several are configured"),
    ({"strain": 0.01}, "cmd: unknown command None"),
    ({"cmd": "status", "verbose": True}, "verbose: unknown key"),
    ({"cmd": "stop", "actuator": "nobody"}, "unknown actuator 'nobody'"),
]


@pytest.mark.parametrize(("request_", "reason"), REFUSALS)
def test_refusals_say_why_and_change_nothing(server, request_, reason):
    with ControlClient(server.path) as c:
        reply = c.call(request_)
    assert reply["ok"] is False and "result" not in reply
    assert reason in reply["reason"], reply["reason"]
    assert server.drain() == []
    rec = server.records[-1]
    assert not rec.accepted and reason in rec.reason
    validate_message("/commands", rec.to_log(1.0))


def test_malformed_lines_get_error_replies(server):
    s = raw(server.path)
    for line, reason in [
        (b"not json\n", "request is not valid JSON"),
        (b"[1, 2]\n", "request must be a JSON object"),
        (b'{"cmd": "status", "id": true}\n', "id: must be an integer or a string"),
        (b"\xff\xfe\n", "request is not UTF-8"),
    ]:
        s.sendall(line)
        reply = readline(s)
        assert reply["ok"] is False and reason in reply["reason"] and reply["id"] is None
    s.sendall(b'\n  \n{"cmd": "status", "id": "abc"}\n')  # blank lines are ignored
    assert readline(s)["id"] == "abc"
    s.close()
    assert server.drain() == []


def test_oversized_request_is_refused_and_dropped(server):
    s = raw(server.path)
    s.sendall(b'{"cmd": "status", "pad": "' + b"x" * (MAX_REQUEST_BYTES + 10))
    reply = readline(s)
    assert reply["ok"] is False and f"larger than {MAX_REQUEST_BYTES} bytes" in reply["reason"]
    assert s.recv(100) == b""  # dropped
    s.close()
    assert server.stats()["oversize"] == 1
    assert server.records[-1].request.startswith('{"cmd": "status"')
    assert len(server.records[-1].request) <= 4096
    with ControlClient(server.path) as c:  # the server carries on
        assert c.status()["server"]["oversize"] == 1


def test_status_serves_the_published_snapshot(server):
    with ControlClient(server.path) as c:
        assert c.status()["status"] is None
        server.publish_status({"state": "running", "actuators": {"left": {"strain": float("nan")}}})
        got = c.status()
        assert got["status"]["state"] == "running"
        assert got["status"]["actuators"]["left"]["strain"] is None  # nan -> null
        assert got["server"]["requests"] == 2


def test_a_stuck_client_blocks_nobody(server):
    stuck = raw(server.path)
    stuck.sendall(b'{"cmd": "set", "actuator": "le')  # half a request, never finished
    assert server.drain() == []
    with ControlClient(server.path) as c:
        c.set(0.01, actuator="left")
    assert len(server.drain()) == 1
    stuck.close()


def test_a_client_that_never_reads_is_dropped(server):
    greedy = raw(server.path)
    greedy.settimeout(10)
    server.publish_status({"pad": "y" * 2000})
    dropped = False
    try:
        for _ in range(5000):  # ~10 MB of replies never read
            greedy.sendall(b'{"cmd": "status"}\n')
    except (BrokenPipeError, ConnectionResetError):
        dropped = True
    assert dropped or wait_for(lambda: server.stats()["clients"] == 0)
    with ControlClient(server.path) as c:
        assert c.status()["server"]["clients"] == 1
    greedy.close()


def test_too_many_clients(server):
    socks = [raw(server.path) for _ in range(MAX_CLIENTS)]
    assert wait_for(lambda: server.stats()["clients"] == MAX_CLIENTS)
    extra = raw(server.path)
    reply = readline(extra)
    assert reply["ok"] is False and "busy" in reply["reason"]
    extra.close()
    for s in socks:
        s.close()
    assert wait_for(lambda: server.stats()["clients"] == 0)


def test_busy_queue_refuses(sockdir):
    srv = ControlServer(config(), sockdir / "s.sock", max_queue=2).start()
    try:
        with ControlClient(srv.path) as c:
            c.set(0.01, actuator="left")
            c.set(0.02, actuator="left")
            with pytest.raises(RefusedError, match="busy: 2 commands wait"):
                c.set(0.03, actuator="left")
            assert [x.strain for x in srv.drain()] == [0.01, 0.02]
            c.set(0.03, actuator="left")
    finally:
        srv.stop()


def test_single_actuator_needs_no_name_and_reload_updates_ranges(sockdir):
    srv = ControlServer(config(("wire",)), sockdir / "s.sock").start()
    try:
        with ControlClient(srv.path) as c:
            c.set(0.03)
            wide = validate_config({"actuator": [{"name": "wire", "strain_max": 0.05}]}, env=ENV)
            with pytest.raises(RefusedError, match="outside"):
                c.set(0.045)
            srv.update_config(wide)
            c.set(0.045)
        assert [x.strain for x in srv.drain()] == [0.03, 0.045]
    finally:
        srv.stop()


def test_stale_socket_is_replaced_live_one_is_not(sockdir):
    path = sockdir / "smactl.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(path))
    dead.close()  # a socket file nobody listens on: left by a killed daemon
    srv = ControlServer(config(), path).start()
    try:
        with pytest.raises(ControlError, match="another smactl daemon is listening"):
            ControlServer(config(), path).start()
        with ControlClient(path) as c:
            assert c.status()["server"]["clients"] == 1
    finally:
        srv.stop()
    path.write_text("not a socket")
    with pytest.raises(ControlError, match="exists and is not a socket"):
        ControlServer(config(), path).start()


def mkdir_mode(parent: Path, name: str, mode: int) -> Path:
    d = parent / name
    d.mkdir()
    os.chmod(d, mode)  # whatever the umask
    return d


def test_unsafe_directory_and_long_path_refused(sockdir):
    open_dir = mkdir_mode(sockdir, "open", 0o777)
    with pytest.raises(ControlError, match="world-writable"):
        ControlServer(config(), open_dir / "s.sock").start()
    with pytest.raises(ControlError, match="too long"):
        ControlServer(config(), sockdir / ("x" * 120) / "s.sock").start()
    created = sockdir / "new" / "dir"
    ControlServer(config(), created / "s.sock").start().stop()
    assert created.is_dir()


def test_client_errors_without_a_daemon(sockdir):
    with pytest.raises(ControlError, match="no daemon running"):
        ControlClient(sockdir / "missing.sock").status()


def test_concurrent_clients_get_their_own_replies(server):
    errors = []

    def worker(k):
        try:
            with ControlClient(server.path) as c:
                for i in range(50):
                    reply = c.call({"cmd": "status", "id": f"{k}-{i}"})
                    assert reply["id"] == f"{k}-{i}" and reply["ok"]
        except Exception as err:
            errors.append(err)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert not errors
    assert server.stats()["requests"] == 400


def test_callback_failure_does_not_stop_the_server(sockdir):
    def boom(record):
        raise RuntimeError("logger gone")

    srv = ControlServer(config(), sockdir / "s.sock", on_request=boom).start()
    try:
        with ControlClient(srv.path) as c:
            c.set(0.01, actuator="left")
            assert c.status()["server"]["callback_errors"] == 1
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def shared_server():
    d = Path(tempfile.mkdtemp(prefix="smactl-", dir="/tmp"))
    srv = ControlServer(config(), d / "smactl.sock").start()
    yield srv
    srv.stop()
    shutil.rmtree(d, ignore_errors=True)


@settings(max_examples=150)
@given(line=st.binary(max_size=300).filter(lambda b: b"\n" not in b and b.strip()))
def test_any_line_gets_exactly_one_reply(shared_server, line):
    s = raw(shared_server.path)
    try:
        s.sendall(line + b"\n")
        reply = readline(s)
        assert set(reply) >= {"id", "ok"} and isinstance(reply["ok"], bool)
        assert ("reason" in reply) != ("result" in reply)
    finally:
        s.close()
    shared_server.drain()


@settings(max_examples=150)
@given(strain=st.floats(-0.1, 0.1), actuator=st.sampled_from(["left", "right", "other"]))
def test_set_accepted_exactly_when_valid(shared_server, strain, actuator):
    with ControlClient(shared_server.path) as c:
        ok = actuator != "other" and 0.0 <= strain <= 0.04
        try:
            c.set(strain, actuator=actuator)
        except RefusedError:
            assert not ok
        else:
            assert ok
    cmds = shared_server.drain()
    if ok:
        assert len(cmds) == 1 and cmds[0].strain == strain
    else:
        assert cmds == []


# -- issue 17: a request line must never end the socket thread ---------------------------------

KILLER_LINES = [
    (b"[" * 2000, "nested deeper than 16 levels"),  # RecursionError in json.loads
    (b'{"cmd": "status", "id": ' + b"9" * 5000 + b"}", "integer of more than 100 digits"),
    (b'{"cmd": "set", "x": ' + b"[" * 17 + b"]" * 17 + b"}", "nested deeper than 16 levels"),
    (b'{"cmd": "stop", "cmd": "set"}', "duplicate key 'cmd'"),
]


@pytest.mark.parametrize(
    ("line", "reason"), KILLER_LINES, ids=["brackets", "digits", "nesting", "duplicate"]
)
def test_a_hostile_line_is_refused_and_the_server_lives(server, line, reason):
    s = raw(server.path)
    s.sendall(line + b"\n")
    got = readline(s)
    assert got["ok"] is False and reason in got["reason"], got
    s.close()
    assert server.records[-1].request == line[:4096].decode() and not server.records[-1].accepted
    with ControlClient(server.path, timeout=2) as c:  # the same server still answers
        assert c.status()["server"]["refused"] == 1
        assert c.stop() == {"queued": "stop"}
    assert [type(x) for x in server.drain()] == [StopCommand]


class _Unserialisable(dict):
    def items(self):
        raise RuntimeError("a snapshot that breaks json.dumps")


def test_an_internal_error_is_answered_counted_and_logged(server):
    server.publish_status(_Unserialisable(state="running"))
    with ControlClient(server.path, timeout=2) as c:
        reply = c.call({"cmd": "status", "id": 5})
        assert reply == {"id": 5, "ok": False, "reason": "internal error: RuntimeError"}
        server.publish_status({"state": "running"})
        assert c.status()["server"]["internal_errors"] == 1
        assert c.stop() == {"queued": "stop"}
    rec = server.records[0]
    assert (rec.accepted, rec.reason, rec.id, rec.cmd) == (
        False,
        "internal error: RuntimeError",
        5,
        "status",
    )


def test_a_failing_client_event_drops_that_client_only(sockdir):
    from smactl.loop.control.protocol import reply
    from smactl.loop.control.transport import Connections, bind

    def handle(line, *_):
        if line == b"boom":
            raise RuntimeError("a bug below the server's catch-all")
        return reply(None, True, result={"echo": line.decode()})

    listener, _ = bind(sockdir / "t.sock", 0o600)
    counts: dict[str, int] = {}
    conns = Connections(listener, handle, lambda head: b"", counts)
    stop = threading.Event()
    thread = threading.Thread(target=conns.serve, args=(stop,), daemon=True)
    thread.start()
    try:
        bad, good = raw(sockdir / "t.sock"), raw(sockdir / "t.sock")
        bad.sendall(b"boom\n")
        assert bad.recv(100) == b""  # that client is dropped
        good.sendall(b"hello\n")
        assert readline(good)["result"] == {"echo": "hello"}  # the others are still served
        assert counts["transport_errors"] == 1 and thread.is_alive()
        bad.close()
        good.close()
    finally:
        stop.set()
        conns.wake()
        thread.join(5)
        conns.drop_all()
        listener.close()
        conns.close()


def test_traj_file_from_a_device_or_a_fifo_is_refused_at_once(server, sockdir):
    fifo = sockdir / "fifo.csv"
    os.mkfifo(fifo)
    with ControlClient(server.path, timeout=2) as c:
        for path in ("/dev/zero", str(fifo)):
            start = time.monotonic()
            with pytest.raises(RefusedError, match=r"cannot read .* as a trajectory file"):
                c.traj("file", actuator="left", path=path)
            assert time.monotonic() - start < 1.0
        assert c.stop() == {"queued": "stop"}  # the socket thread was never held


def test_socket_directory_must_be_ours_and_private():
    from smactl.loop.control.transport import dir_refusal

    d = stat.S_IFDIR
    me, other, root = 1000, 1001, 0
    assert dir_refusal(d | 0o750, me, me) is None
    assert dir_refusal(d | 0o755, root, me) is None  # /run
    assert dir_refusal(d | 0o700, root, root) is None
    assert "belongs to uid 1001" in dir_refusal(d | 0o700, other, me)  # a pre-made /tmp/smactl-UID
    assert "belongs to uid 1001" in dir_refusal(d | 0o700, other, root)
    assert dir_refusal(d | 0o770, me, me) == "is group-writable"
    assert dir_refusal(d | 0o757, me, me) == "is world-writable"
    assert dir_refusal(d | stat.S_ISVTX | 0o777, root, me) == "is world-writable"  # /tmp itself
    assert dir_refusal(stat.S_IFREG | 0o600, me, me) == "is not a directory"


def test_group_writable_or_unreachable_directory_refused(sockdir):
    shared = mkdir_mode(sockdir, "shared", 0o770)
    with pytest.raises(ControlError, match="group-writable: refusing"):
        ControlServer(config(), shared / "s.sock").start()
    (sockdir / "file").write_text("")
    with pytest.raises(ControlError, match="cannot create or reach the socket's directory"):
        ControlServer(config(), sockdir / "file" / "sub" / "s.sock").start()


# -- issue 17: operators always get in ---------------------------------------------------------


def test_idle_and_partial_line_clients_are_closed(sockdir):
    srv = ControlServer(config(), sockdir / "s.sock", idle_s=0.3).start()
    try:
        idle, partial = raw(srv.path), raw(srv.path)
        partial.sendall(b'{"cmd": "status", "id": 1')  # never finished
        with ControlClient(srv.path) as busy:
            for _ in range(8):  # a client that keeps asking is never idle
                busy.status()
                time.sleep(0.1)
            for s in (idle, partial):
                notice = {"id": None, "ok": False, "reason": "idle for 0.3 s: closed"}
                assert readline(s) == {**notice, "closed": True}
                assert s.recv(100) == b""
                s.close()
            assert busy.status()["server"]["idle_closed"] == 2
            time.sleep(0.5)  # idle itself now: closed, and opened again by the next request
            assert busy.stop() == {"queued": "stop"}
    finally:
        srv.stop()


def test_the_idlest_client_gives_its_slot_to_a_newcomer(sockdir, monkeypatch):
    monkeypatch.setattr("smactl.loop.control.transport.EVICT_IDLE_S", 0.2)
    srv = ControlServer(config(), sockdir / "s.sock").start()
    try:
        socks = [raw(srv.path) for _ in range(MAX_CLIENTS)]
        assert wait_for(lambda: srv.stats()["clients"] == MAX_CLIENTS)
        time.sleep(0.3)
        with ControlClient(srv.path) as c:  # a full slot: any command, any number of them
            assert c.set(0.01, actuator="left") == {"queued": "set", "actuator": "left"}
            assert c.status()["server"]["evicted"] == 1
        assert readline(socks[0])["reason"].startswith("closed: idle for")
    finally:
        srv.stop()


def test_status_and_stop_get_through_100_abusive_clients(server):
    abusers = Abusers(server.path, 100).start()
    try:
        assert wait_for(lambda: abusers.reconnects > 100, timeout=10)  # the storm is on
        assert wait_for(lambda: server.stats()["throttled"] > 0, timeout=10)
        for _ in range(3):
            with ControlClient(server.path, timeout=10) as c:
                assert c.status()["server"]["clients"] >= MAX_CLIENTS
                assert c.stop() == {"queued": "stop"}
        with ControlClient(server.path, timeout=10) as c:  # a reserved slot serves no `set`
            with pytest.raises(RefusedError, match=r"busy: 16 clients connected \(only status"):
                c.set(0.01, actuator="left")
    finally:
        abusers.stop()
    assert [type(x) for x in server.drain()] == [StopCommand] * 3
    assert any(r.cmd == "stop" and r.accepted for r in server.records)


def test_socket_idle_s_is_configured_bounded_and_followed(sockdir):
    from smactl.config.problems import ConfigError

    assert config().daemon.socket_idle_s == 30.0
    for bad, why in [(0.5, "greater than or equal to 1"), (1e308, "less than or equal to 3600")]:
        with pytest.raises(
            ConfigError, match=re.escape(f"socket_idle_s = {bad!r}: Input should be {why}")
        ):
            validate_config({"daemon": {"socket_idle_s": bad}, "actuator": [{"name": "w"}]})
    quick = validate_config({"daemon": {"socket_idle_s": 1}, "actuator": [{"name": "w"}]}, env=ENV)
    srv = ControlServer(config(), sockdir / "s.sock").start()
    try:
        idle = raw(srv.path)
        srv.update_config(quick)  # a reload applies it to the connections from then on
        assert readline(idle)["reason"] == "idle for 1 s: closed"
    finally:
        srv.stop()
