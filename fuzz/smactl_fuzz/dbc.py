"""Target `dbc`: CAN frames through the DBC decoder (`smactl.daq.can.Codec.decode`, CRC-8 and
cantools) and, a batch at a time, through a `CanBackend` reading them off python-can's
`virtual` bus.

What must hold for any frame: `decode` returns None (a foreign frame), a decoded message or
raises `FrameError`, nothing else; a decoded frame has one of the DBC's identifiers, 8 bytes
and a CRC that matches, every signal a number; a valid frame with one to three bits flipped
(payload, CRC or identifier) is never decoded as one of ours, three bits flipped only rarely
(the CRC's Hamming distance over a frame is 3: those are counted, `3 flipped bits passed the
CRC`, not crashes). The backend's `read()` never
raises for frames, and every reading it gives is NaN or exactly what a CRC-valid measurement
frame carried.

Inputs: frames with any identifier (ours, 11-bit, 29-bit), flags, DLC and data; valid frames of
every message (encoded with random signal values) and their bit-flipped mutants.
"""

from __future__ import annotations

import math
import os
import random
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import can
from hypothesis import strategies as st

from smactl.daq.can import MEASUREMENT, CanBackend, Codec, FrameError, crc8
from smactl_fuzz.harness import Target, expect
from smactl_fuzz.mutate import BATCH, batches

ACTUATORS = ("a0", "a1")
#: A frame as the fuzzer makes it: (id, extended, remote, error, dlc, data, bits flipped from
#: a valid frame: 0 for a valid one, -1 if it was not made from one).
Frame = tuple[int, bool, bool, bool, int, bytes, int]


@dataclass
class Setup:
    """The codec, an open backend and the bus the fuzzer sends on; the readings sent."""

    codec: Codec
    backend: CanBackend
    bus: can.BusABC
    sent: set[tuple[float, float, float]] = field(default_factory=set)
    pending: list[can.Message] = field(default_factory=list)


@contextmanager
def setup() -> Iterator[Setup]:
    """A `CanBackend` open on a private virtual bus, and a second handle to send on."""
    channel = f"smactl-fuzz-{os.getpid()}"
    backend = CanBackend(interface="virtual", channel=channel, timeout_s=10.0)
    bus = can.Bus(interface="virtual", channel=channel)
    backend.open(list(ACTUATORS))
    try:
        yield Setup(backend.codec, backend, bus)
    finally:
        backend.close()
        bus.shutdown()


def _valid(codec: Codec) -> st.SearchStrategy[Frame]:
    """A valid frame of one of the DBC's messages, with random signal values in range."""
    messages = sorted(codec.messages.values(), key=lambda m: m.frame_id)

    def encode(p: tuple[int, int]) -> Frame:
        index, seed = p
        msg = messages[index % len(messages)]
        rng = random.Random(seed)
        signals: dict[str, float] = {}
        for sig in msg.signals:
            lo, hi = float(sig.minimum or 0), float(sig.maximum or 0)
            raw = rng.randint(round(lo / sig.scale), round(hi / sig.scale))
            signals[sig.name] = raw * sig.scale
        if "Channel" in signals:
            signals["Channel"] = rng.randrange(3)  # the mapped ones, 0 and 1, and one not
        frame = codec.encode(msg.name, {k: v for k, v in signals.items() if k != "Crc"})
        return (frame.arbitration_id, False, False, False, 8, bytes(frame.data), 0)

    return st.tuples(st.integers(0, 100), st.integers(0, 2**32)).map(encode)


def _any(codec: Codec) -> st.SearchStrategy[Frame]:
    ids = st.one_of(
        st.sampled_from(sorted(codec.by_id)), st.integers(0, 0x7FF), st.integers(0, 2**29 - 1)
    )
    return st.tuples(
        ids,
        st.booleans(),
        st.booleans(),
        st.booleans(),
        st.integers(0, 15),
        st.binary(max_size=9),
        st.just(-1),
    )


def _variant(f: Frame, rng: random.Random) -> Frame:
    """`f` with 1 to 3 distinct bits flipped, in its 11 identifier bits or its data."""
    fid, ext, rtr, err, dlc, data, base = f
    bits = (*range(11), *(11 + i for i in range(8 * len(data))))
    flips = rng.sample(bits, k=min(len(bits), rng.randint(1, 3)))
    out = bytearray(data)
    for b in flips:
        if b < 11:
            fid ^= 1 << b
        else:
            out[(b - 11) // 8] ^= 1 << ((b - 11) % 8)
    return (fid, ext, rtr, err, dlc, bytes(out), -1 if base < 0 else len(flips))


def _message(f: Frame) -> can.Message:
    fid, ext, rtr, err, dlc, data, _ = f
    return can.Message(
        arbitration_id=fid,
        is_extended_id=ext,
        is_remote_frame=rtr,
        is_error_frame=err,
        dlc=dlc,
        data=data,
        check=False,
    )


def _decoded(s: Setup, frame: can.Message, decoded: tuple[str, dict[str, Any]], flips: int) -> str:
    name, signals = decoded
    data = bytes(frame.data)
    expect(frame.arbitration_id in s.codec.by_id and len(data) == 8, f"accepted {frame}")
    expect(crc8(frame.arbitration_id, data[:7]) == data[7], f"accepted a bad CRC: {frame}")
    expect(flips not in (1, 2), f"{flips} flipped bits accepted as {name}: {frame}")
    expect(all(isinstance(v, float | int) for v in signals.values()), f"signals {signals}")
    if name == MEASUREMENT:  # what the backend may now read (whatever the fuzzer flipped)
        s.sent.add((signals["Strain"], signals["Current"], signals["Voltage"]))
    if flips == 3:  # CRC-8/SAE-J1850 over 9 bytes has distance 3: some 3-bit errors pass
        return "3 flipped bits passed the CRC"
    return f"decoded {name}"


def _read(s: Setup) -> None:
    """Send the batch's frames to the backend and read: every reading NaN or one sent."""
    for m in s.pending:
        s.bus.send(m)
    s.pending.clear()
    sample = s.backend.read()
    for name in ACTUATORS:
        a = sample.actuators[name]
        if math.isnan(a.strain):
            continue
        got = (a.strain, a.current_a, a.voltage_v)
        expect(got in s.sent, f"{name} reads {got}, which no CRC-valid frame carried")


def make_check(s: Setup) -> Any:
    """The check of one frame (see the module doc); every `BATCH` frames, a backend read."""
    count = 0

    def check(f: Frame) -> str:
        nonlocal count
        try:
            frame = _message(f)
        except (ValueError, TypeError):  # python-can's own refusal of an impossible frame
            return "not a frame"
        try:
            decoded = s.codec.decode(frame)
        except FrameError:
            outcome = "garbled"
        else:
            outcome = "foreign" if decoded is None else _decoded(s, frame, decoded, f[6])
        if not frame.is_error_frame:
            s.pending.append(frame)
        count += 1
        if count % BATCH == 0:
            _read(s)
        return outcome

    return check


def target() -> Target:
    """The `dbc` target."""

    def strategy(s: Setup) -> st.SearchStrategy[list[Any]]:
        return batches(st.one_of(_valid(s.codec), _any(s.codec)), _variant)

    return Target(
        name="dbc", doc=__doc__ or "", strategy=strategy, make_check=make_check, setup=setup
    )
