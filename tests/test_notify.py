"""systemd notify protocol against real datagram sockets (the unit file: test_systemd_unit.py)."""

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import uuid
from importlib import resources
from pathlib import Path

import pytest

from smactl.loop.notify import Notifier

UNIT = Path(str(resources.files("smactl") / "data" / "smactl.service"))


@pytest.fixture
def receiver():
    d = Path(tempfile.mkdtemp(prefix="smactl-", dir="/tmp"))
    path = d / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2)
    yield str(path), sock
    sock.close()
    shutil.rmtree(d, ignore_errors=True)


def recv(sock) -> str:
    return sock.recv(4096).decode()


def test_messages_on_a_path_socket(receiver):
    path, sock = receiver
    n = Notifier({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready("running: 2 actuators")
    assert recv(sock) == "READY=1\nSTATUS=running: 2 actuators"
    assert n.status("line one\nline two")
    assert recv(sock) == "STATUS=line one line two"  # one line, always
    assert n.watchdog() and recv(sock) == "WATCHDOG=1"
    assert n.stopping() and recv(sock) == "STOPPING=1"
    before = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
    assert n.reloading("reloading config")
    lines = recv(sock).split("\n")
    after = time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000
    assert lines[0] == "RELOADING=1" and lines[2] == "STATUS=reloading config"
    key, usec = lines[1].split("=")
    assert key == "MONOTONIC_USEC" and before <= int(usec) <= after
    assert n.sent == 5 and n.errors == 0
    n.close()


def test_abstract_namespace():
    name = f"smactl-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2)
    try:
        n = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert recv(sock) == "READY=1"
    finally:
        sock.close()


def test_outside_systemd_everything_is_a_quiet_no_op():
    n = Notifier({})
    assert not n.enabled and n.watchdog_interval_s is None
    assert not n.ready() and not n.kick(0.0) and n.errors == 0
    assert not Notifier({"NOTIFY_SOCKET": "vsock:2:1234"}).enabled


def test_receiver_gone_is_counted_not_raised(receiver):
    path, sock = receiver
    n = Notifier({"NOTIFY_SOCKET": path})
    sock.close()
    os.unlink(path)
    assert n.ready() is False
    assert n.errors == 1 and "FileNotFoundError" in n.last_error


def test_watchdog_interval_and_rate_limit(receiver):
    path, sock = receiver
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}
    n = Notifier(env)
    assert n.watchdog_interval_s == 2.0
    assert n.kick(10.0) and recv(sock) == "WATCHDOG=1"
    assert not n.kick(10.9)  # within half the interval
    assert n.kick(11.0) and recv(sock) == "WATCHDOG=1"
    assert Notifier({**env, "WATCHDOG_PID": str(os.getpid())}).watchdog_interval_s == 2.0
    assert Notifier({**env, "WATCHDOG_PID": str(os.getpid() + 1)}).watchdog_interval_s is None
    assert Notifier({**env, "WATCHDOG_USEC": "soon"}).watchdog_interval_s is None
    assert Notifier({**env, "WATCHDOG_USEC": "0"}).watchdog_interval_s is None


def test_a_child_process_notifies_through_the_environment(receiver):
    """The way systemd uses it: the variables come from the environment of the service."""
    path, sock = receiver
    code = textwrap.dedent(
        """
        from smactl.loop.notify import Notifier
        n = Notifier()
        assert n.watchdog_interval_s == 0.5, n.watchdog_interval_s
        n.ready("up"); n.kick(); n.stopping()
        """
    )
    env = {**os.environ, "NOTIFY_SOCKET": path, "WATCHDOG_USEC": "500000"}
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=30)
    assert [recv(sock) for _ in range(3)] == ["READY=1\nSTATUS=up", "WATCHDOG=1", "STOPPING=1"]
