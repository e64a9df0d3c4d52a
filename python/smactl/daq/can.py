"""The `can` DAQ backend: python-can (any interface) with frames packed by cantools from the DBC
that ships with the package (`smactl/data/smactl.dbc`, protocol described in its comments).

Frames (classic CAN, 8 bytes, little endian): `SMA_Command` (host -> device, per actuator channel:
current, enable, sequence counter), `SMA_Measurement` (device -> host: strain, current, voltage,
sequence counter), `SMA_HostHeartbeat` / `SMA_DeviceHeartbeat`, and `SMA_Bridge12` /
`SMA_Bridge34` (the four half-bridge voltages of a force-sensor channel, paired by sequence).
Every frame carries a CRC-8 over its identifier and payload, so a garbled frame is rejected.

Failure semantics (the `DaqBackend` contract): a silent bus, a lost or garbled frame, or a reading
older than `timeout_s` gives `nan` readings (with the age visible in `ActuatorSample.t`, and
`t = -inf` for a channel never heard from); never an exception. `DaqError` is raised only when
the bus itself fails (python-can raises on receive, the bus is off, or `max_send_errors`
consecutive sends fail). Counters of every anomaly are in `diagnostics()`.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, cast

import can
import cantools
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from smactl.daq.base import ActuatorSample, BridgeSample, DaqError, Sample

#: Highest current a command frame carries (smactl's absolute bound, `HARD_MAX_CURRENT_A`;
#: the DBC's 16-bit range ends at 6.5535 A).
MAX_COMMAND_A = 6.5
#: The drives a channel can have (`[daq.options] inputs`) and the DBC's `Drive` code of each.
DRIVES = {"current": 0, "pwm": 1}
#: Number of channels a frame can address (the DBC's `Channel` range).
MAX_CHANNELS = 16

HOST_HEARTBEAT = "SMA_HostHeartbeat"
DEVICE_HEARTBEAT = "SMA_DeviceHeartbeat"
COMMAND = "SMA_Command"
MEASUREMENT = "SMA_Measurement"
BRIDGE12 = "SMA_Bridge12"
BRIDGE34 = "SMA_Bridge34"

STATE_IDLE, STATE_RUNNING, STATE_STOPPING = 0, 1, 2
STATUS_FAULT, STATUS_HOST_TIMEOUT, STATUS_OVERTEMP = 1, 2, 4


def default_dbc_path() -> Path:
    """The DBC file shipped in the package."""
    return Path(str(resources.files("smactl") / "data" / "smactl.dbc"))


def _crc8_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_CRC_TABLE = _crc8_table()


def crc8(frame_id: int, payload: bytes) -> int:
    """CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over the identifier's two bytes
    (low first) and `payload` (data bytes 0..6)."""
    crc = 0xFF
    for byte in (frame_id & 0xFF, (frame_id >> 8) & 0xFF, *payload):
        crc = _CRC_TABLE[crc ^ byte]
    return crc ^ 0xFF


class FrameError(ValueError):
    """A frame with one of our identifiers that is not a valid frame (length, CRC, fields)."""


class Codec:
    """Packs and unpacks smactl frames with cantools from the DBC, CRC included."""

    def __init__(self, dbc: str | Path | None = None) -> None:
        path = Path(dbc) if dbc is not None else default_dbc_path()
        # Typed as the CAN database it is for a DBC (load_file's declared return is a union
        # with the diagnostics database, which has no `messages` and fails below as before).
        self.db = cast(
            cantools.database.can.Database, cantools.database.load_file(str(path), strict=True)
        )
        self.messages = {m.name: m for m in self.db.messages}
        needed = (HOST_HEARTBEAT, DEVICE_HEARTBEAT, COMMAND, MEASUREMENT, BRIDGE12, BRIDGE34)
        missing = [n for n in needed if n not in self.messages]
        if missing:
            raise ValueError(f"DBC {path} lacks message(s) {', '.join(missing)}")
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self.ids = {name: self.messages[name].frame_id for name in needed}
        # Per message: (signal, scale, offset, raw value of its "Invalid" choice or None).
        self._scaling: dict[str, list[tuple[str, float, float, int | None]]] = {}
        for m in self.db.messages:
            rows = []
            for sig in m.signals:
                choices: Mapping[int, object] = sig.choices or {}
                invalid = next((int(k) for k, v in choices.items() if str(v) == "Invalid"), None)
                rows.append((sig.name, float(sig.scale), float(sig.offset), invalid))
            self._scaling[m.name] = rows

    def encode(self, name: str, signals: Mapping[str, Any]) -> can.Message:
        """A frame `name` with `signals` (Crc computed). Raises cantools' EncodeError on a
        value outside the DBC range."""
        msg = self.messages[name]
        data = bytearray(msg.encode({**signals, "Crc": 0}, strict=True))
        data[7] = crc8(msg.frame_id, bytes(data[:7]))
        return can.Message(arbitration_id=msg.frame_id, data=bytes(data), is_extended_id=False)

    def decode(self, frame: can.Message) -> tuple[str, dict[str, Any]] | None:
        """(message name, signals) for one of our frames, None for a foreign frame; raises
        `FrameError` when a frame with our identifier is garbled. A signal's `Invalid` choice
        (its sentinel raw value) decodes to nan."""
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
            return None
        msg = self.by_id.get(frame.arbitration_id)
        if msg is None:
            return None
        data = bytes(frame.data)
        if len(data) != 8 or frame.dlc != 8:
            raise FrameError(f"{msg.name}: {len(data)} data bytes, expected 8")
        if crc8(frame.arbitration_id, data[:7]) != data[7]:
            raise FrameError(f"{msg.name}: CRC mismatch")
        try:
            # Not a container message, and no choices or scaling: a plain mapping of numbers.
            raw = cast("Mapping[str, float]", msg.decode(data, decode_choices=False, scaling=False))
        except Exception as err:  # cantools raises several types on bad data
            raise FrameError(f"{msg.name}: {err}") from err
        signals: dict[str, Any] = {}
        for sig_name, scale, offset, invalid in self._scaling[msg.name]:
            value = raw[sig_name]
            signals[sig_name] = math.nan if value == invalid else value * scale + offset
        return msg.name, signals


class CanOptions(BaseModel):
    """`[daq.options]` of the `can` backend."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    interface: str = Field("socketcan", description="python-can interface (socketcan, pcan, ...)")
    channel: str | int = Field("can0", description="python-can channel (e.g. can0)")
    bitrate: int | None = Field(None, gt=0, description="Bitrate, if the interface sets it")
    bus_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="Further keyword arguments of can.Bus"
    )
    dbc: Path | None = Field(None, description="DBC file; default: the one shipped")
    channels: dict[str, int] | None = Field(
        None, description="Actuator name -> channel 0..15; default: config order"
    )
    inputs: dict[str, Literal["current", "pwm"]] = Field(
        default_factory=dict,
        description='Actuator name -> its driver: "current" (default; the command is a current, '
        'A) or "pwm" (the command is a duty 0..1 of the device\'s supply); must be the '
        "actuator's input",
    )
    sensor_channels: dict[str, int] | None = Field(
        None, description="Sensor name -> channel 0..15; default: config order"
    )
    timeout_s: float = Field(
        0.1, gt=0, le=10.0, description="A measurement older than this reads as nan (<= 10 s)"
    )
    heartbeat_s: float = Field(0.1, gt=0, le=1.0, description="Host heartbeat period")
    device_timeout_ms: int = Field(
        500,
        ge=10,
        le=65535,
        description="The device zeroes its outputs after this long without a host heartbeat",
    )
    send_timeout_s: float = Field(0.002, ge=0, le=0.1, description="Per-frame send timeout")
    max_send_errors: int = Field(
        3, ge=1, le=1000, description="Consecutive failed sends before the bus counts as failed"
    )
    max_frames_per_read: int = Field(
        10_000,
        ge=1,
        le=1_000_000,
        description="Frames drained per read() at most (bounds a flooded bus)",
    )
    max_bridge_samples: int = Field(
        4096, ge=1, le=1_000_000, description="Bridge samples buffered per sensor between reads"
    )


def open_bus(options: CanOptions) -> can.BusABC:
    """The python-can bus `options` name (interface, channel, bitrate, further keywords);
    `DaqError` when it cannot be opened. Opening sends nothing."""
    kwargs = dict(options.bus_kwargs)
    if options.bitrate is not None:
        kwargs["bitrate"] = options.bitrate
    try:
        return can.Bus(interface=options.interface, channel=options.channel, **kwargs)
    except Exception as err:  # python-can raises many types for a missing interface
        raise DaqError(f"cannot open CAN bus {options.interface}:{options.channel}: {err}") from err


def probe_bus(options: Mapping[str, Any]) -> None:
    """Open the bus of the backend's `[daq.options]` and shut it down at once, sending nothing
    (`smactl config check`): `DaqError` if `smactl run` could not open it."""
    try:
        parsed = CanOptions.model_validate(options)
    except ValidationError as err:
        raise DaqError(f"invalid can backend options: {err}") from err
    open_bus(parsed).shutdown()


@dataclass(slots=True)
class _PendingBridge:
    seq: int
    t: float
    volts: list[float] = field(default_factory=lambda: [math.nan] * 4)
    halves: int = 0  # bit 0: Bridge12 received, bit 1: Bridge34


_NEVER = ActuatorSample(t=-math.inf, strain=math.nan)


class CanBackend:
    """A hardware `DaqBackend` on a CAN bus. Options: see `CanOptions`."""

    Options = CanOptions
    hardware = True

    def __init__(self, **options: Any) -> None:
        try:
            self.options = CanOptions.model_validate(options)
        except ValidationError as err:
            raise ValueError(f"invalid can backend options: {err}") from err
        self.codec = Codec(self.options.dbc)
        self._bus: can.BusABC | None = None
        self._closed = False
        self._act_channel: dict[str, int] = {}
        self._chan_act: dict[int, str] = {}
        self._sen_channel: dict[str, int] = {}
        self._chan_sen: dict[int, str] = {}
        self._latest: dict[int, ActuatorSample] = {}
        self._seq_in: dict[tuple[str, int], int] = {}
        self._seq_out: dict[int, int] = {}
        self._hb_seq = 0
        self._pending: dict[int, _PendingBridge] = {}
        self._bridges: dict[str, deque[BridgeSample]] = {}
        self._t0 = 0.0
        self._last_hb = -math.inf
        self._send_failures = 0
        self._device: dict[str, float] = {}
        self._counts: dict[str, int] = dict.fromkeys(
            (
                "frames",
                "foreign",
                "garbled",
                "error_frames",
                "seq_lost",
                "duplicates",
                "unmapped",
                "send_errors",
                "bridge_incomplete",
                "bridge_dropped",
            ),
            0,
        )

    # -- lifecycle -------------------------------------------------------------------------

    def open(self, actuators: Sequence[str], sensors: Sequence[str] = ()) -> None:
        """Connect to the bus, map names to channels, send zero currents and a heartbeat."""
        if self._bus is not None:
            raise DaqError("can backend already open")
        stray = sorted(set(self.options.inputs) - set(actuators))
        if stray:
            raise DaqError(f"[daq.options] inputs names actuators that are not opened: {stray}")
        self._act_channel = self._map("actuator", actuators, self.options.channels)
        self._sen_channel = self._map("sensor", sensors, self.options.sensor_channels)
        self._chan_act = {c: n for n, c in self._act_channel.items()}
        self._chan_sen = {c: n for n, c in self._sen_channel.items()}
        self._bridges = {
            n: deque(maxlen=self.options.max_bridge_samples) for n in self._sen_channel
        }
        self._bus = open_bus(self.options)
        self._closed = False
        self._t0 = time.time()
        self._send_all_zero(STATE_RUNNING)

    def close(self) -> None:
        """Zero every output (Enable = 0), announce stopping, release the bus. Idempotent."""
        bus, self._bus = self._bus, None
        if bus is None or self._closed:
            return
        self._closed = True
        try:
            for ch in self._act_channel.values():
                bus.send(self._command_frame(ch, 0.0), timeout=self.options.send_timeout_s)
            bus.send(self._heartbeat_frame(STATE_STOPPING), timeout=self.options.send_timeout_s)
        except can.CanError:
            pass  # the device's own heartbeat timeout zeroes the outputs
        finally:
            bus.shutdown()

    def advance(self, dt: float) -> None:
        """Hardware: time is the wall clock; nothing to do."""

    # -- I/O -------------------------------------------------------------------------------

    def read(self) -> Sample:
        """Drain the bus and return the latest reading per actuator and the bridge samples
        since the previous read."""
        bus = self._require_bus()
        state = getattr(bus, "state", can.BusState.ACTIVE)
        if state == can.BusState.ERROR:
            raise DaqError(f"CAN bus {self.options.channel} is in the error (bus-off) state")
        now = time.time()
        for _ in range(self.options.max_frames_per_read):
            try:
                frame = bus.recv(timeout=0.0)
            except can.CanError as err:
                raise DaqError(f"CAN receive failed on {self.options.channel}: {err}") from err
            if frame is None:
                break
            self._handle(frame, now)
        t = now - self._t0
        timeout = self.options.timeout_s
        actuators: dict[str, ActuatorSample] = {}
        for name, ch in self._act_channel.items():
            s = self._latest.get(ch)
            if s is None:
                actuators[name] = _NEVER
            elif t - s.t > timeout:
                actuators[name] = ActuatorSample(t=s.t, strain=math.nan)
            else:
                actuators[name] = s
        sensors: dict[str, list[BridgeSample]] = {}
        for name, buf in self._bridges.items():
            sensors[name] = list(buf)
            buf.clear()
        return Sample(t=t, actuators=actuators, sensors=sensors)

    def command(self, currents: Mapping[str, float]) -> None:
        """Send one command frame per named actuator (a non-finite or non-positive current
        disables the output) and the host heartbeat when due."""
        bus = self._require_bus()
        for name, current in currents.items():
            ch = self._act_channel.get(name)
            if ch is None:
                raise ValueError(f"unknown actuator {name!r} (known: {sorted(self._act_channel)})")
            self._send(bus, self._command_frame(ch, current, self.options.inputs.get(name)))
        now = time.monotonic()
        if now - self._last_hb >= self.options.heartbeat_s:
            self._send(bus, self._heartbeat_frame(STATE_RUNNING))
            self._last_hb = now

    def diagnostics(self) -> dict[str, Any]:
        """Counters of every anomaly since open, and the device's last heartbeat."""
        return {**self._counts, "device": dict(self._device)}

    # -- internals -------------------------------------------------------------------------

    def _map(self, kind: str, names: Sequence[str], given: dict[str, int] | None) -> dict[str, int]:
        if given is None:
            if len(names) > MAX_CHANNELS:
                raise DaqError(f"at most {MAX_CHANNELS} {kind} channels on one bus")
            return {n: i for i, n in enumerate(names)}
        missing = [n for n in names if n not in given]
        if missing:
            raise DaqError(f"{kind}(s) {', '.join(missing)} have no CAN channel in [daq.options]")
        out = {n: given[n] for n in names}
        bad = {n: c for n, c in out.items() if not 0 <= c < MAX_CHANNELS}
        if bad:
            raise DaqError(f"{kind} CAN channels out of 0..{MAX_CHANNELS - 1}: {bad}")
        if len(set(out.values())) != len(out):
            raise DaqError(f"two {kind}s share a CAN channel: {out}")
        return out

    def _require_bus(self) -> can.BusABC:
        if self._bus is None:
            raise DaqError("can backend is not open")
        return self._bus

    def _next_seq(self, ch: int) -> int:
        seq = self._seq_out.get(ch, -1) + 1 & 0xFF
        self._seq_out[ch] = seq
        return seq

    def _command_frame(self, ch: int, command: float, drive: str | None = None) -> can.Message:
        """The command frame of channel `ch`: a current (A, capped at `MAX_COMMAND_A`), or for a
        pwm channel a duty (capped at 1); non-finite or non-positive: output off."""
        command = float(command)
        on = math.isfinite(command) and command > 0.0
        sig = {"Channel": ch, "Seq": self._next_seq(ch), "Current": 0.0, "Enable": int(on)}
        if drive == "pwm":
            sig |= {"Drive": DRIVES["pwm"], "Duty": min(command, 1.0) if on else 0.0}
        else:
            sig |= {"Drive": DRIVES["current"], "Duty": 0.0}
            sig["Current"] = min(command, MAX_COMMAND_A) if on else 0.0
        return self.codec.encode(COMMAND, sig)

    def _heartbeat_frame(self, state: int) -> can.Message:
        self._hb_seq = self._hb_seq + 1 & 0xFF
        return self.codec.encode(
            HOST_HEARTBEAT,
            {"Seq": self._hb_seq, "State": state, "TimeoutMs": self.options.device_timeout_ms},
        )

    def _send(self, bus: can.BusABC, frame: can.Message) -> None:
        try:
            bus.send(frame, timeout=self.options.send_timeout_s)
        except can.CanError as err:
            self._counts["send_errors"] += 1
            self._send_failures += 1
            if self._send_failures >= self.options.max_send_errors:
                raise DaqError(
                    f"CAN send failed {self._send_failures} times in a row on "
                    f"{self.options.channel}: {err}"
                ) from err
        else:
            self._send_failures = 0

    def _send_all_zero(self, state: int) -> None:
        bus = self._require_bus()
        for ch in self._act_channel.values():
            self._send(bus, self._command_frame(ch, 0.0))
        self._send(bus, self._heartbeat_frame(state))
        self._last_hb = time.monotonic()

    def _frame_time(self, frame: can.Message, now: float) -> float:
        # Bus timestamps are wall-clock on socketcan and virtual, device-relative on some
        # adapters: use them only when plausible, else the time we drained the frame.
        ts = frame.timestamp
        return (ts if now - 1.0 < ts <= now + 0.01 else now) - self._t0

    def _seq_ok(self, key: tuple[str, int], seq: int) -> bool:
        last = self._seq_in.get(key)
        self._seq_in[key] = seq
        if last is None:
            return True
        step = (seq - last) & 0xFF
        if step == 0:
            self._counts["duplicates"] += 1
            self._seq_in[key] = last
            return False
        if step != 1:
            self._counts["seq_lost"] += step - 1
        return True

    def _handle(self, frame: can.Message, now: float) -> None:
        self._counts["frames"] += 1
        if frame.is_error_frame:
            self._counts["error_frames"] += 1
            return
        try:
            decoded = self.codec.decode(frame)
        except FrameError:
            self._counts["garbled"] += 1
            return
        if decoded is None:
            self._counts["foreign"] += 1
            return
        name, sig = decoded
        t = self._frame_time(frame, now)
        if name == MEASUREMENT:
            ch = int(sig["Channel"])
            if ch not in self._chan_act:
                self._counts["unmapped"] += 1
                return
            if self._seq_ok((name, ch), int(sig["Seq"])):
                self._latest[ch] = ActuatorSample(
                    t=t, strain=sig["Strain"], current_a=sig["Current"], voltage_v=sig["Voltage"]
                )
        elif name in (BRIDGE12, BRIDGE34):
            self._bridge(name, sig, t)
        elif name == DEVICE_HEARTBEAT:
            if self._seq_ok((name, 0), int(sig["Seq"])):
                self._device = {
                    "t": t,
                    "status": sig["Status"],
                    "channels": sig["Channels"],
                    "sensors": sig["Sensors"],
                    "uptime_s": sig["UptimeMs"] / 1000.0,
                }
        # our own command/heartbeat frames echoed back: nothing to do

    def _bridge(self, name: str, sig: dict[str, float], t: float) -> None:
        ch = int(sig["Channel"])
        sensor = self._chan_sen.get(ch)
        if sensor is None:
            self._counts["unmapped"] += 1
            return
        seq = int(sig["Seq"])
        if not self._seq_ok((name, ch), seq):
            return
        pending = self._pending.get(ch)
        if pending is not None and pending.seq != seq:
            self._counts["bridge_incomplete"] += 1
            self._emit(sensor, pending)
            pending = None
        if pending is None:
            pending = self._pending[ch] = _PendingBridge(seq, t)
        if name == BRIDGE12:
            pending.volts[0:2] = sig["V1"], sig["V2"]
            pending.halves |= 1
        else:
            pending.volts[2:4] = sig["V3"], sig["V4"]
            pending.halves |= 2
        pending.t = max(pending.t, t)
        if pending.halves == 3:
            self._emit(sensor, pending)
            del self._pending[ch]

    def _emit(self, sensor: str, p: _PendingBridge) -> None:
        buf = self._bridges[sensor]
        if len(buf) == buf.maxlen:
            self._counts["bridge_dropped"] += 1
        buf.append(BridgeSample(t=p.t, volts=tuple(p.volts)))
