"""The output side of the CAN protocol against a daemon that dies (issue 17, must 5): the host
heartbeat carries `TimeoutMs`, and the device switches its outputs off when it stops (SIGKILL:
nobody says goodbye), stays off when a new daemon starts until that one commands again, and is
told at once on SIGTERM. The contract is docs/drivers.md.

The daemon is a real subprocess (`smactl run`, the `can` backend) and the device emulator runs
in this test's process, so SIGKILL takes the host away and leaves the device. They need a bus
that crosses processes: python-can's `udp_multicast` on an IPv6 *interface-local* group
(`ff11::/16`, scope 1: delivered on this host only, never sent on a network; hop limit 0) and
a port of this test's own (so that parallel runs do not meet). The `virtual` bus lives inside
one process; a socketcan `vcan` needs a kernel module this sandbox does not have ("Unknown
device type"). Every timing on the device's side is the emulator's own record of what it did
(`switch_offs`, on this process's monotonic clock) and the order of the frames it sent; on the
host's side, the daemon's `stopping` event. Nothing is read off the daemon's wall clock.
"""

from __future__ import annotations

import os
import random
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from daemon_helpers import DaemonProc, make_config
from daemon_logs import validate_all
from smactl.daq.can import (
    COMMAND,
    DEVICE_HEARTBEAT,
    MEASUREMENT,
    STATUS_HOST_TIMEOUT,
    Codec,
)
from smactl.daq.emulator import DeviceEmulator
from smactl.mcaplog import read_log

PERIOD = 0.03
TIMEOUT_MS = 500  # the daemon's [daq.options] device_timeout_ms, announced in its heartbeat
#: What the emulator may add to the timeout: its loop polls the bus every 5 ms at most; the
#: rest is this (loaded, 2-core) machine's scheduling of the emulator's thread.
MARGIN_S = 0.1


class Listener:
    """A third station on the bus: every frame the device sends, decoded, with its arrival."""

    def __init__(self, bus_options: dict[str, Any]) -> None:
        self.bus = can.Bus(**bus_options)
        self.codec = Codec()
        self.frames: list[tuple[float, str, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            frame = self.bus.recv(timeout=0.05)
            if frame is None:
                continue
            decoded = self.codec.decode(frame)
            if decoded is not None:
                self.frames.append((time.monotonic(), *decoded))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.bus.shutdown()


@pytest.fixture
def bus_options() -> dict[str, Any]:
    """udp_multicast on an interface-local group and a port of this test's own."""
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    return {
        "interface": "udp_multicast",
        "channel": f"ff11::5ac7:{rng.randrange(1, 0xFFFF):x}",
        "port": rng.randrange(20000, 60000),
        "hop_limit": 0,
    }


@pytest.fixture
def device(bus_options: dict[str, Any]) -> Iterator[DeviceEmulator]:
    opts = {k: v for k, v in bus_options.items() if k != "interface"}
    emu = DeviceEmulator(bus_options["interface"], channels=1, period_s=0.01, **opts)
    with emu:
        yield emu
    assert emu.error is None, emu.error


def _wait(cond: Any, timeout: float = 20.0, what: str = "") -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f"not reached: {what}"
        time.sleep(0.01)


def _daemon(tmp_path: Path, sock: Path, bus_options: dict[str, Any], model: Path) -> DaemonProc:
    cfg = make_config(
        tmp_path / "c.toml",
        socket_path=sock,
        log_dir=tmp_path / "logs",
        backend="can",
        options={
            "interface": bus_options["interface"],
            "channel": bus_options["channel"],
            "bus_kwargs": {"port": bus_options["port"], "hop_limit": 0},
            "timeout_s": 0.1,
            "device_timeout_ms": TIMEOUT_MS,
        },
        period_s=PERIOD,
        state_dir=tmp_path / "state",
        actuators=[{"name": "wire1", "model": model, "mode": "open-loop"}],
    )
    d = DaemonProc(cfg, sock)
    d.wait_ready()
    return d


def _driven(device: DeviceEmulator, d: DaemonProc, amps: float = 0.3) -> None:
    assert d.cli("set", "--current", str(amps)).returncode == 0
    _wait(lambda: device.state(0)[0] == pytest.approx(amps, abs=1e-3), what="device driven")
    assert device.outputs_on()


def test_killed_daemon_device_off_within_timeout_then_sigterm_within_a_period(
    tmp_path: Path, sockdir: Path, model_file: Path, bus_options: dict[str, Any], device: Any
) -> None:
    listener = Listener(bus_options)
    sock = sockdir / "s.sock"
    try:
        d = _daemon(tmp_path, sock, bus_options, model_file)
        try:
            _driven(device, d)
            # Past a log flush (log_flush_s 0.5 s), so the killed run's log has a chunk to read
            # (the CLI now starts in a tenth of a second: the kill used to come later by itself).
            d.wait_until(d.status()["t"] + 0.6)
            killed = time.monotonic()
            d.proc.send_signal(signal.SIGKILL)
            d.proc.wait(timeout=10)
            _wait(lambda: device.switch_offs, timeout=5 * TIMEOUT_MS / 1000, what="switch-off")
        finally:
            d.kill()
        (off,) = device.switch_offs
        # The device's own record: off because the heartbeat timed out, after the announced
        # TimeoutMs (not sooner: the host had not said anything) plus at most the margin.
        assert off.reason == "timeout" and off.timeout_s == TIMEOUT_MS / 1000
        assert off.currents == (pytest.approx(0.3, abs=1e-3),)
        assert off.last_heartbeat < killed
        assert off.timeout_s <= off.at - off.last_heartbeat <= off.timeout_s + MARGIN_S
        assert device.state(0)[0] == 0.0 and not device.outputs_on()
        # ... and its frames say so, in the order it sent them: driving when the host died, then
        # from the first measurement at zero on, every one at zero and every heartbeat with
        # bit 2 (host timed out) set.
        time.sleep(0.3)
        sent = [(n, sig) for at, n, sig in list(listener.frames) if at > killed]
        currents = [sig["Current"] for n, sig in sent if n == MEASUREMENT]
        assert currents[0] == pytest.approx(0.3, abs=2e-3)
        first_off = next(
            i for i, (n, sig) in enumerate(sent) if n == MEASUREMENT and not sig["Current"]
        )
        later = sent[first_off:]
        assert all(sig["Current"] == 0.0 for n, sig in later if n == MEASUREMENT)
        beats = [int(sig["Status"]) for n, sig in later if n == DEVICE_HEARTBEAT]
        assert beats and all(b & STATUS_HOST_TIMEOUT for b in beats)

        # A new daemon: its heartbeats bring the device back, but nothing is driven until it
        # commands a current (it starts idle): off until a heartbeat *and* a command.
        d = _daemon(tmp_path, sock, bus_options, model_file)
        try:
            d.wait_until(d.status()["t"] + 0.5)
            assert device.outputs_on() and device.state(0)[0] == 0.0
            _driven(device, d, 0.25)
            assert len(device.switch_offs) == 1  # (no timeout in between)
            term = time.monotonic()
            assert d.stop(signal.SIGTERM) == 0
        finally:
            d.kill()
        # SIGTERM: the host says it stops (zero commands, State = stopping) at once; the
        # device is off within one period of the signal by its own record.
        stop = device.switch_offs[-1]
        assert len(device.switch_offs) == 2 and stop.reason == "stopping"
        assert stop.currents == (0.0,)  # the zero command came first, then State = stopping
        assert stop.at - term <= PERIOD + MARGIN_S
        assert device.state(0)[0] == 0.0 and not device.outputs_on()
        assert not list(device.commands)[-1]["Enable"]
        cmds = [sig for _, n, sig in list(listener.frames) if n == COMMAND]
        assert cmds and not cmds[-1]["Enable"]  # the listener hears the host's last zero too
    finally:
        listener.close()

    first, second = sorted((tmp_path / "logs").glob("*.mcap"))
    cut = read_log(first)
    assert not cut.complete  # the killed run's log, cut short, still reads and validates
    validate_all(cut)
    log = read_log(second)
    assert log.complete
    validate_all(log)
    control = log.topic("/sma/wire1/control")
    assert control[-1]["command_a"] == 0.0 and control[-2]["command_a"] > 0.2
    (stopping,) = [e for e in log.topic("/events") if e["code"] == "stopping"]
    assert 0.0 <= stopping["latency_s"] <= PERIOD  # the zeroing period ran at once
