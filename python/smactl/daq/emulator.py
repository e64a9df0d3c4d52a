"""A device emulator: the other end of the `can` backend's bus, speaking the shipped DBC.

A thread that receives `SMA_Command` and `SMA_HostHeartbeat` frames and sends
`SMA_Measurement`, `SMA_DeviceHeartbeat` and the `SMA_Bridge12/34` pairs, driving a simple
first-order wire per channel: temperature `C dT/dt = i^2 R - G (T - T_a)` (the loss term of
(2.18) with the Table 2.1 wire, without the h2 term), integrated exactly between ticks, and a
smooth strain `eps_max * s((T_mid - T) / width)` that falls as the wire heats and contracts, as
the simulated wire's and every model's does (no hysteresis: this is a bus test fixture, not the
plant).

It keeps the driver's side of the host contract (docs/drivers.md): every output off when no
valid `SMA_HostHeartbeat` arrived for the `TimeoutMs` the last one announced, or when the host
says it is stopping; off until a new heartbeat *and* then a new command (a command that arrives
while the outputs are off is not obeyed, so a host that comes back drives nothing until it
commands again); status bit 2 (`STATUS_HOST_TIMEOUT`) in its heartbeat while timed out. Each
switch-off is recorded in `switch_offs` (when, why, the heartbeat it timed out after).

Fault injection for tests: `silent` (send nothing), `skip(n)` (lose the next n measurement
frames per channel: sequence gaps), `corrupt(n)` (send the next n with a wrong CRC), and
`send_raw(frame)`.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import can

from smactl.daq.can import (
    BRIDGE12,
    BRIDGE34,
    COMMAND,
    DEVICE_HEARTBEAT,
    HOST_HEARTBEAT,
    MEASUREMENT,
    STATE_STOPPING,
    STATUS_HOST_TIMEOUT,
    Codec,
    FrameError,
)


@dataclass(frozen=True, slots=True)
class WireParams:
    """The emulated wire: 0.254 mm x 10 cm Flexinol with Table 2.1's thermal numbers."""

    heat_capacity_j_per_k: float = 0.03166 * 0.8368  # m c_p
    conductance_w_per_k: float = 55.0 * math.pi * 0.254e-3 * 0.1  # h0 A l
    resistance_ohm: float = 2.0
    ambient_c: float = 21.0
    strain_max: float = 0.045
    t_mid_c: float = 68.0
    width_c: float = 6.0
    #: Supply voltage of a PWM channel (V): a duty D heats with D Vs^2 / R.
    supply_v: float = 12.0

    def steady_c(self, current_a: float) -> float:
        """Steady-state temperature at a constant current."""
        return self.steady_power_c(current_a**2 * self.resistance_ohm)

    def steady_power_c(self, power_w: float) -> float:
        """Steady-state temperature at a constant electrical power (W)."""
        return self.ambient_c + power_w / self.conductance_w_per_k

    def pwm_power_w(self, duty: float) -> float:
        """Power of a PWM duty averaged over the period, `D Vs^2 / R`."""
        return duty * self.supply_v**2 / self.resistance_ohm

    def strain(self, temp_c: float) -> float:
        """Strain (fraction) at a temperature: `strain_max` cold, towards 0 hot."""
        return self.strain_max / (1.0 + math.exp((temp_c - self.t_mid_c) / self.width_c))


@dataclass(frozen=True, slots=True)
class SwitchOff:
    """One time the emulated driver switched its outputs off on its own (monotonic clock, s):
    `reason` "timeout" (no host heartbeat for `timeout_s` since `last_heartbeat`) or
    "stopping" (the host said so); `currents` those it was driving just before."""

    at: float
    reason: str
    last_heartbeat: float
    timeout_s: float
    currents: tuple[float, ...]


@dataclass(slots=True)
class _Channel:
    #: The current (a current channel) or the average current (a PWM channel), A.
    current_a: float = 0.0
    #: The PWM duty commanded (0 on a current channel).
    duty: float = 0.0
    temp_c: float = 21.0
    seq: int = 0
    skip: int = 0
    corrupt: int = 0
    last_cmd_seq: int | None = None
    cmd_seq_gaps: int = 0


class DeviceEmulator:
    """Emulated driver/DAQ board on a python-can bus (e.g. `interface="virtual"`).

    `channels` actuator channels and `sensors` bridge channels; measurements every `period_s`,
    bridge samples every `sensor_period_s` (250 Hz, the thesis's sampling), heartbeat every
    `heartbeat_s`; the measured strain carries `strain_noise` RMS of noise (seeded by `seed`).
    Use as a context manager or `start()` / `stop()`.
    """

    def __init__(
        self,
        interface: str = "virtual",
        channel: str | int = "smactl",
        *,
        channels: int = 1,
        sensors: int = 0,
        period_s: float = 0.01,
        sensor_period_s: float = 0.004,
        heartbeat_s: float = 0.1,
        wire: WireParams | None = None,
        bridge_volts: tuple[float, float, float, float] = (0.5, -0.25, 1.0, -2.0),
        strain_noise: float = 0.0,
        seed: int = 0,
        **bus_kwargs: Any,
    ) -> None:
        self.codec = Codec()
        self.wire = wire or WireParams()
        self.period_s = period_s
        self.sensor_period_s = sensor_period_s
        self.heartbeat_s = heartbeat_s
        self.bridge_volts = bridge_volts
        #: RMS of the noise on the measured strain (0: none, every repeat bit-identical).
        self.strain_noise = strain_noise
        self._rng = random.Random(seed)
        self._bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)
        self._ch = [_Channel(temp_c=self.wire.ambient_c) for _ in range(channels)]
        self._sensors = sensors
        self._sensor_seq = [0] * sensors
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._host_deadline = -math.inf  # outputs off until the first host heartbeat
        self._host_stopping = False
        self._host_seen = -math.inf
        self._host_timeout_s = 0.0
        self._was_on = False
        self.switch_offs: list[SwitchOff] = []
        self._hb_seq = 0
        self._t_start = time.monotonic()
        self.silent = False
        self.garbled_in = 0
        self.commands: deque[dict[str, float]] = deque(maxlen=10_000)
        self.error: BaseException | None = None
        self._turns = 0  # the device loop's iterations (`sync`)
        self._turned = threading.Condition()

    # -- control ---------------------------------------------------------------------------

    def start(self) -> DeviceEmulator:
        """Start the device thread."""
        self._thread = threading.Thread(target=self._run, name="can-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and release the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._bus.shutdown()

    def __enter__(self) -> DeviceEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def skip(self, n: int) -> None:
        """Lose the next `n` measurement frames of every channel (their Seq still counts)."""
        with self._lock:
            for c in self._ch:
                c.skip += n

    def corrupt(self, n: int) -> None:
        """Send the next `n` measurement frames of every channel with a wrong CRC."""
        with self._lock:
            for c in self._ch:
                c.corrupt += n

    def send_raw(self, frame: can.Message) -> None:
        """Put any frame on the bus (garbage injection)."""
        self._bus.send(frame)

    def sync(self, timeout_s: float = 1.0) -> bool:
        """Wait until the device has taken every frame sent before the call (a whole turn of its
        loop begun after it), as a device on its own processor would have by then; False if it
        did not within `timeout_s`. Tests call it before reading `state` so that the device's
        thread being starved on a loaded machine is not taken for the host being late."""
        with self._turned:
            goal = self._turns + 2
            return self._turned.wait_for(lambda: self._turns >= goal, timeout_s)

    def state(self, ch: int) -> tuple[float, float, float]:
        """(applied current A, temperature C, strain) of channel `ch`, now."""
        with self._lock:
            c = self._ch[ch]
            return c.current_a, c.temp_c, self.wire.strain(c.temp_c)

    def outputs_on(self) -> bool:
        """False while the host heartbeat is missing or the host said it is stopping."""
        return not self._host_timed_out() and not self._host_stopping

    def _host_timed_out(self) -> bool:
        return time.monotonic() >= self._host_deadline

    def command_seq_gaps(self, ch: int) -> int:
        """Lost command frames seen on channel `ch` (from the Seq counter)."""
        with self._lock:
            return self._ch[ch].cmd_seq_gaps

    # -- the device ------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # surfaced to the test through `error`
            self.error = err

    def _loop(self) -> None:
        now = time.monotonic()
        last = now
        next_meas = next_bridge = next_hb = now
        while not self._stop.is_set():
            wait = max(0.0, min(next_meas, next_bridge, next_hb) - time.monotonic())
            frame = self._bus.recv(timeout=min(wait, 0.005))
            while frame is not None:
                self._receive(frame)
                frame = self._bus.recv(timeout=0.0)
            now = time.monotonic()
            self._integrate(now - last)
            last = now
            if now >= next_meas:
                self._send_measurements()
                next_meas = max(next_meas + self.period_s, now)
            if self._sensors and now >= next_bridge:
                self._send_bridges()
                next_bridge = max(next_bridge + self.sensor_period_s, now)
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = max(next_hb + self.heartbeat_s, now)
            with self._turned:
                self._turns += 1
                self._turned.notify_all()

    def _receive(self, frame: can.Message) -> None:
        try:
            decoded = self.codec.decode(frame)
        except FrameError:
            self.garbled_in += 1
            return
        if decoded is None:
            return
        name, sig = decoded
        if name == HOST_HEARTBEAT:
            now = time.monotonic()
            self._host_seen, self._host_timeout_s = now, sig["TimeoutMs"] / 1000.0
            self._host_deadline = now + self._host_timeout_s
            self._host_stopping = int(sig["State"]) == STATE_STOPPING
        elif name == COMMAND:
            ch = int(sig["Channel"])
            if ch >= len(self._ch):
                return
            self.commands.append(sig)
            with self._lock:
                c = self._ch[ch]
                seq = int(sig["Seq"])
                if c.last_cmd_seq is not None and (seq - c.last_cmd_seq) & 0xFF != 1:
                    c.cmd_seq_gaps += ((seq - c.last_cmd_seq) & 0xFF) - 1
                c.last_cmd_seq = seq
                # Off (timed out, stopping): a command is not obeyed until the host is back.
                on = bool(sig["Enable"]) and self.outputs_on()
                pwm = int(sig.get("Drive", 0)) == 1
                c.duty = float(sig["Duty"]) if on and pwm else 0.0
                w = self.wire
                c.current_a = (
                    c.duty * w.supply_v / w.resistance_ohm if pwm else sig["Current"] if on else 0.0
                )

    def _integrate(self, dt: float) -> None:
        on = self.outputs_on()
        w = self.wire
        decay = math.exp(-dt * w.conductance_w_per_k / w.heat_capacity_j_per_k)
        with self._lock:
            if self._was_on and not on:
                self._switched_off()
            self._was_on = on
            for c in self._ch:
                if not on:
                    c.current_a, c.duty = 0.0, 0.0
                if c.duty > 0.0:
                    steady = w.steady_power_c(w.pwm_power_w(c.duty))
                else:
                    steady = w.steady_c(c.current_a)
                c.temp_c = steady + (c.temp_c - steady) * decay

    def _switched_off(self) -> None:
        """Record the switch-off (the outputs are zeroed by the caller)."""
        self.switch_offs.append(
            SwitchOff(
                at=time.monotonic(),
                reason="stopping" if self._host_stopping else "timeout",
                last_heartbeat=self._host_seen,
                timeout_s=self._host_timeout_s,
                currents=tuple(c.current_a for c in self._ch),
            )
        )

    def _send(self, frame: can.Message) -> None:
        if not self.silent:
            self._bus.send(frame)

    def _send_measurements(self) -> None:
        w = self.wire
        for i, c in enumerate(self._ch):
            with self._lock:
                c.seq = c.seq + 1 & 0xFF
                noise = self._rng.gauss(0.0, self.strain_noise) if self.strain_noise else 0.0
                strain = max(-0.065, min(0.065, w.strain(c.temp_c) + noise))
                amps = min(c.current_a, 4.09)
                volts = min(amps * w.resistance_ohm, 10.2)
                frame = self.codec.encode(
                    MEASUREMENT,
                    {
                        "Channel": i,
                        "Seq": c.seq,
                        "Strain": strain,
                        "Current": amps,
                        "Voltage": volts,
                    },
                )
                if c.skip > 0:
                    c.skip -= 1
                    continue
                if c.corrupt > 0:
                    c.corrupt -= 1
                    data = bytearray(frame.data)
                    data[7] ^= 0x5A
                    frame.data = data
            self._send(frame)

    def _send_bridges(self) -> None:
        t = time.monotonic() - self._t_start
        ripple = 0.01 * math.sin(2 * math.pi * 1.0 * t)
        v = [x + ripple for x in self.bridge_volts]
        for s in range(self._sensors):
            self._sensor_seq[s] = seq = self._sensor_seq[s] + 1 & 0xFF
            self._send(
                self.codec.encode(BRIDGE12, {"Channel": s, "Seq": seq, "V1": v[0], "V2": v[1]})
            )
            self._send(
                self.codec.encode(BRIDGE34, {"Channel": s, "Seq": seq, "V3": v[2], "V4": v[3]})
            )

    def _send_heartbeat(self) -> None:
        self._hb_seq = self._hb_seq + 1 & 0xFF
        status = STATUS_HOST_TIMEOUT if self._host_timed_out() else 0
        uptime = int((time.monotonic() - self._t_start) * 1000) & 0xFFFFFF
        self._send(
            self.codec.encode(
                DEVICE_HEARTBEAT,
                {
                    "Seq": self._hb_seq,
                    "Status": status,
                    "Channels": len(self._ch),
                    "Sensors": self._sensors,
                    "UptimeMs": uptime,
                },
            )
        )
