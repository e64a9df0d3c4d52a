"""The CAN backend against the device emulator on python-can's `virtual` bus (no mocks)."""

import contextlib
import math
import random
import time
import uuid
from collections.abc import Iterator

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smactl import config as cfg
from smactl.daq.base import DaqBackend, DaqError
from smactl.daq.can import (
    BRIDGE12,
    COMMAND,
    MEASUREMENT,
    CanBackend,
    Codec,
    FrameError,
    crc8,
    default_dbc_path,
)
from smactl.daq.emulator import DeviceEmulator, WireParams
from smactl.daq.plugins import create_backend

# A wire ten times faster than the real one, so a test sees it move within a second.
FAST = WireParams(heat_capacity_j_per_k=0.03166 * 0.8368 / 10)
CODEC = Codec()
#: The command frame's drive signals of a current channel (what a version-1 host sent: zeros).
CURRENT = {"Drive": 0, "Duty": 0.0}


@pytest.fixture
def bus_name() -> str:
    return f"smactl-test-{uuid.uuid4().hex}"


@pytest.fixture
def emulator(bus_name) -> Iterator[DeviceEmulator]:
    emu = DeviceEmulator("virtual", bus_name, channels=2, sensors=1, period_s=0.01, wire=FAST)
    emu.start()
    yield emu
    emu.stop()
    assert emu.error is None, emu.error


def std(frame_id: int, data: bytes) -> can.Message:
    """A standard (11-bit) frame; python-can's default is an extended identifier."""
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def backend(bus_name: str, **opts) -> CanBackend:
    b = CanBackend(interface="virtual", channel=bus_name, **opts)
    b.open(["left", "right"], ["shaft"])
    return b


@contextlib.contextmanager
def opened(bus_name: str, **opts) -> Iterator[CanBackend]:
    """`backend(...)`, closed at the end of the block whatever happens in it."""
    b = backend(bus_name, **opts)
    try:
        yield b
    finally:
        b.close()


def run(b: CanBackend, seconds: float, currents: dict[str, float]):
    """Drive the backend like the daemon does (read, command) at 100 Hz; all samples."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(b.read())
        b.command(currents)
        time.sleep(0.01)
    return out


def test_dbc_is_the_shipped_one_and_consistent():
    db = CODEC.db
    assert default_dbc_path().is_file()
    ids = [m.frame_id for m in db.messages]
    assert len(ids) == len(set(ids)) and all(m.length == 8 for m in db.messages)
    assert all(not m.is_extended_frame for m in db.messages)
    # The command current range holds the config's absolute bound (6.5 A) and stops at 16 bits.
    current = db.get_message_by_name(COMMAND).get_signal_by_name("Current")
    assert current.maximum == 6.5535 >= cfg.HARD_MAX_CURRENT_A
    with pytest.raises(Exception, match="Current"):
        CODEC.encode(COMMAND, {"Channel": 0, "Seq": 0, "Current": 7.0, "Enable": 1, **CURRENT})
    duty = db.get_message_by_name(COMMAND).get_signal_by_name("Duty")
    assert (duty.minimum, duty.maximum) == (0.0, 1.0)


def test_backend_implements_the_protocol_and_resolves_by_name(bus_name):
    b = create_backend("can", {"interface": "virtual", "channel": bus_name})
    assert isinstance(b, DaqBackend) and b.hardware is True
    b.close()  # never opened: a no-op


def test_closed_loop_with_emulator(emulator, bus_name):
    with opened(bus_name, timeout_s=0.25) as b:
        samples = run(b, 1.0, {"left": 0.45, "right": 0.2})
        last = samples[-1]
        left, right = last.actuators["left"], last.actuators["right"]
        assert last.t - left.t < 0.25 and last.t - right.t < 0.25
        assert left.current_a == pytest.approx(0.45, abs=1e-3)
        assert right.current_a == pytest.approx(0.2, abs=1e-3)
        assert left.resistance_ohm == pytest.approx(2.0, rel=0.02)
        # the reading is the emulator's wire (to the frame's resolution and a period's lag)
        _, _, strain_now = emulator.state(0)
        assert left.strain == pytest.approx(strain_now, abs=2e-3)
        # the hotter wire contracts more (strain falls as it heats), and it fell over the run
        assert left.strain < right.strain
        first = next(s for s in samples if math.isfinite(s.actuators["left"].strain))
        assert left.strain < first.actuators["left"].strain - 1e-3
        # bridges: four finite voltages at ~250 Hz, close to the emulator's levels
        bridge = [x for s in samples for x in s.sensors["shaft"]]
        assert 100 < len(bridge) <= 260  # 250 Hz for 1 s (fewer if this machine is loaded)
        assert all(len(x.volts) == 4 and all(map(math.isfinite, x.volts)) for x in bridge)
        assert bridge[-1].volts == pytest.approx((0.5, -0.25, 1.0, -2.0), abs=0.0125)
        d = b.diagnostics()
        assert d["garbled"] == 0 and d["seq_lost"] == 0 and d["bridge_incomplete"] == 0
        assert d["device"]["channels"] == 2 and d["device"]["status"] == 0
        assert emulator.command_seq_gaps(0) == 0
    time.sleep(0.05)
    assert emulator.state(0)[0] == 0.0 and emulator.state(1)[0] == 0.0
    assert not emulator.outputs_on()  # the host announced it is stopping
    last_cmd = [c for c in emulator.commands if c["Channel"] == 0][-1]
    assert last_cmd["Enable"] == 0 and last_cmd["Current"] == 0.0


def test_silent_bus_gives_nan_never_an_exception(bus_name):
    with opened(bus_name) as b:
        for s in run(b, 0.2, {"left": 0.3, "right": 0.3}):
            for a in s.actuators.values():
                assert math.isnan(a.strain) and a.t == -math.inf
            assert s.sensors["shaft"] == []


def test_device_going_silent_turns_readings_stale(emulator, bus_name):
    with opened(bus_name, timeout_s=0.1) as b:
        assert math.isfinite(run(b, 0.3, {"left": 0.3})[-1].actuators["left"].strain)
        emulator.silent = True
        samples = run(b, 0.4, {"left": 0.3})
        last = samples[-1].actuators["left"]
        assert math.isnan(last.strain) and math.isnan(last.current_a)
        assert samples[-1].t - last.t > 0.3  # the age of the last good frame stays visible
        emulator.silent = False
        assert math.isfinite(run(b, 0.3, {"left": 0.3})[-1].actuators["left"].strain)


def test_device_zeroes_outputs_without_host_heartbeat(emulator, bus_name):
    # 250 ms: 25 command periods of margin, so a loaded machine's scheduling gap does not
    # look like a stalled host (100 ms tripped once in a CI run on 2 shared cores).
    with opened(bus_name, device_timeout_ms=250) as b:
        run(b, 0.3, {"left": 0.4})
        assert emulator.state(0)[0] == pytest.approx(0.4, abs=1e-3)
        time.sleep(0.75)  # the host stalls: no heartbeat, no command
        assert not emulator.outputs_on() and emulator.state(0)[0] == 0.0
        sample = run(b, 0.2, {"left": 0.4})[-1]
        assert sample.actuators["left"].current_a == pytest.approx(0.4, abs=1e-3)  # resumed


def test_skipped_and_corrupted_frames_are_counted_not_raised(emulator, bus_name):
    with opened(bus_name, timeout_s=0.25) as b:
        run(b, 0.2, {"left": 0.3})
        emulator.skip(5)
        emulator.corrupt(4)
        run(b, 0.3, {"left": 0.3})
        d = b.diagnostics()
        # 5 skipped + 4 rejected frames per channel show as lost sequence numbers
        assert d["seq_lost"] == 2 * (5 + 4)
        assert d["garbled"] == 2 * 4
        assert math.isfinite(b.read().actuators["left"].strain)


def test_garbage_frames_never_raise_and_never_become_readings(emulator, bus_name):
    b = backend(bus_name, timeout_s=0.25)
    rng = random.Random(1234)
    ours = [m.frame_id for m in CODEC.db.messages]
    injector = can.Bus(interface="virtual", channel=bus_name)
    try:
        run(b, 0.2, {"left": 0.3})
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            for _ in range(20):
                fid = rng.choice([*ours, rng.randrange(0x800)])
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
                injector.send(std(fid, data))
            s = b.read()
            b.command({"left": 0.3})
            a = s.actuators["left"]
            # every reading is the emulator's (finite, physical), never a garbage value
            assert math.isfinite(a.strain) and 0.0 <= a.strain <= FAST.strain_max + 1e-3
            assert a.current_a == pytest.approx(0.3, abs=1e-3)
            for x in s.sensors["shaft"]:
                assert x.volts == pytest.approx((0.5, -0.25, 1.0, -2.0), abs=0.0125)
            time.sleep(0.01)
        d = b.diagnostics()
        assert d["garbled"] > 100 and d["foreign"] > 0
    finally:
        injector.shutdown()
        b.close()


def test_garbage_only_bus_reads_nan(bus_name):
    b = backend(bus_name)
    injector = can.Bus(interface="virtual", channel=bus_name)
    try:
        good = CODEC.encode(
            MEASUREMENT, {"Channel": 0, "Seq": 1, "Strain": 0.01, "Current": 0.3, "Voltage": 0.6}
        )
        bad = bytearray(good.data)
        bad[2] ^= 0x01  # one flipped bit in the strain
        injector.send(std(good.arbitration_id, bytes(bad)))
        injector.send(std(good.arbitration_id, good.data[:7]))
        time.sleep(0.01)
        s = b.read()
        assert math.isnan(s.actuators["left"].strain)
        assert b.diagnostics()["garbled"] == 2
        injector.send(good)
        time.sleep(0.01)
        assert b.read().actuators["left"].strain == pytest.approx(0.01, abs=2e-6)
    finally:
        injector.shutdown()
        b.close()


def test_bus_failure_raises_daq_error(bus_name):
    b = backend(bus_name)
    b._bus.shutdown()  # the interface goes away underneath the backend
    with pytest.raises(DaqError, match="receive failed"):
        b.read()
    with pytest.raises(DaqError, match="send failed 3 times"):
        for _ in range(3):
            b.command({"left": 0.2})
    b.close()
    b.close()  # twice is fine
    with pytest.raises(DaqError, match="not open"):
        b.read()


def test_open_errors_are_daq_errors(bus_name):
    with pytest.raises(DaqError, match="cannot open CAN bus"):
        CanBackend(interface="no-such-interface", channel="x").open(["a"])
    with pytest.raises(DaqError, match="no CAN channel"):
        CanBackend(interface="virtual", channel=bus_name, channels={"a": 0}).open(["a", "b"])
    with pytest.raises(ValueError, match="timeout_s"):
        CanBackend(interface="virtual", channel=bus_name, timeout_s=-1)


def test_explicit_channel_map(emulator, bus_name):
    b = CanBackend(interface="virtual", channel=bus_name, channels={"x": 1})
    b.open(["x"])
    try:
        s = run(b, 0.3, {"x": 0.35})[-1]
        assert emulator.state(1)[0] == pytest.approx(0.35, abs=1e-3)
        assert emulator.state(0)[0] == 0.0
        assert s.actuators["x"].current_a == pytest.approx(0.35, abs=1e-3)
        assert b.diagnostics()["unmapped"] > 0  # channel 0's frames are not ours
    finally:
        b.close()


def test_non_finite_or_negative_current_disables_output(emulator, bus_name):
    with opened(bus_name) as b:
        run(b, 0.2, {"left": 0.4, "right": 0.4})
        run(b, 0.2, {"left": math.nan, "right": -1.0})
        assert emulator.state(0)[0] == 0.0 and emulator.state(1)[0] == 0.0
        with pytest.raises(ValueError, match="unknown actuator"):
            b.command({"nobody": 0.1})


@given(
    channel=st.integers(0, 15),
    seq=st.integers(0, 255),
    strain=st.floats(-0.065, 0.065),
    current=st.floats(0.0, 4.09),
    voltage=st.floats(0.0, 10.2),
    bit=st.integers(0, 63),
)
def test_measurement_roundtrip_and_single_bit_errors_detected(
    channel, seq, strain, current, voltage, bit
):
    frame = CODEC.encode(
        MEASUREMENT,
        {"Channel": channel, "Seq": seq, "Strain": strain, "Current": current, "Voltage": voltage},
    )
    name, sig = CODEC.decode(frame)
    assert name == MEASUREMENT and sig["Channel"] == channel and sig["Seq"] == seq
    assert abs(sig["Strain"] - strain) <= 1e-6 + 1e-12
    assert abs(sig["Current"] - current) <= 0.0005 + 1e-12
    assert abs(sig["Voltage"] - voltage) <= 0.00125 + 1e-12
    data = bytearray(frame.data)
    data[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(FrameError):
        CODEC.decode(std(frame.arbitration_id, bytes(data)))


@given(volts=st.lists(st.floats(-16.38, 16.38), min_size=2, max_size=2))
def test_frame_under_another_id_is_rejected(volts):
    frame = CODEC.encode(BRIDGE12, {"Channel": 0, "Seq": 0, "V1": volts[0], "V2": volts[1]})
    moved = std(CODEC.ids[MEASUREMENT], frame.data)
    with pytest.raises(FrameError, match="CRC"):
        CODEC.decode(moved)


def test_crc8_check_value():
    # CRC-8/SAE-J1850 check value over "123456789" is 0x4B (the standard catalogue).
    payload = b"3456789"
    assert crc8(0x3231, payload) == 0x4B
