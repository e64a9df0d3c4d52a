"""The fault matrix (issue 17, must 7): every fault a DAQ, a wire or a bus can have, injected by the
`fault` backend from a config (or, for what belongs to the bus itself, by breaking the bus), on
the simulated wire and on the CAN backend against the device emulator. Each row is asserted from
the run's MCAP log, read back, in periods:

- the safe state (command_a == 0 on /sma/w/control and the fault in /sma/w/state) no later than
  one period after the fault's detection threshold (`stale_timeout_s`, `frozen_timeout_s`,
  `response_timeout_s`, the temperature limit, ...) is passed, and on CAN the emulated device's
  output at zero from the period after (or, where no command can reach it, within its heartbeat
  timeout);
- never a command outside [0, u_max_a] (and, closed loop, none between 0 and u_min_a);
- the right event on /events, at that period;
- the latch: held at zero until cleared, the clear refused while the cause is present (where
  the cause shows at zero current), accepted once it is gone, idle at zero after it;
- the log intact: complete, nothing dropped, every message valid against its schema.

Not here, because they need a whole daemon process (and are covered where named):

- log write failure: `test_daemon_log_failure.py::
  test_a_stopped_log_is_said_and_safe_unless_told_otherwise` (the daemon under RLIMIT_FSIZE held
  at zero with `log_failed`, or kept going when told);
- SIGTERM: `test_daemon_e2e.py::test_set_track_mode_reload_and_stop_through_the_cli` (every
  current to zero within one period of the signal, in the last period logged);
- SIGKILL: `test_daemon_latch.py::test_a_fault_latches_survives_a_kill_and_is_cleared_by_a_person`
  (a latch survives kill -9, on the fault backend from a config) and
  `test_daemon_e2e.py::test_sigkill_loses_at_most_the_last_second` (the cut log reads); the
  device at zero within its heartbeat timeout after a kill is the heartbeat test's.

A failed MPC solve cannot be provoked from the DAQ side any more: the only way was a measured
resistance far off (a V/I of 2e10 ohm sent the temperature estimate to -1e157 C), now refused as
`resistance_out_of_band` (the "failed solve" row); the core's own answer to a solve that fails is
tested where it can be provoked, at the controller (`test_a_failed_solve_is_zero_current`).
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest

import test_daemon_e2e
import test_daemon_latch
import test_daemon_log_failure
from fault_rig import DEVICE_TIMEOUT_MS, MODEL, TS, Periods, Rig, build
from smactl import _core
from smactl.daq.can import Codec
from smactl.runner.verify import HeatOnly

#: Every actuator's current limits (the config's defaults).
U_MIN, U_MAX = 0.15, 0.5
#: The staleness limit: the loop's default, three periods.
STALE_S = 3 * TS
#: Each backend's drive before and after the fault starts (closed loop on the simulated wire,
#: whose model is the package's; open loop on the emulated one, which no model fits as well).
DRIVE = {
    "sim": ({"mode": "mpc", "setpoint": 0.03}, {}),
    "can": ({"mode": "open-loop"}, {"current_a": 0.25}),
}
#: A reference the model expects the wire to heat for (the heater check's rows).
HEAT = {"sim": {"strain": 0.015}, "can": {"current_a": 0.4}}
#: The heater check's timeout per backend: a few of the wire's time constants.
RESPONSE_S = {"sim": 3.0, "can": 1.0}


@dataclass(frozen=True)
class Row:
    """One fault of the matrix and what the loop must answer it with."""

    name: str
    #: The fault code of the safe state (or, for `safe=False`, the event).
    code: str
    #: The fault backend's faults (`start_s` and `duration_s` are the row's).
    faults: tuple[Mapping[str, Any], ...] = ()
    #: More [[actuator]] keys.
    actuator: Mapping[str, Any] = field(default_factory=dict)
    #: The detection threshold after the fault's start (s); from the last good reading (the
    #: period before) when `from_reading`.
    threshold_s: float = 0.0
    from_reading: bool = False
    #: How long the fault lasts (s; per backend where they differ).
    duration_s: float | Mapping[str, float] = 0.4
    #: The warm-up before it, per backend (s).
    warm_s: Mapping[str, float] = field(default_factory=lambda: {"sim": 1.0, "can": 0.6})
    #: A new reference at the fault's start (per backend).
    step: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    #: Whether the cause shows at zero current (then a clear must be refused while it lasts).
    cause_visible: bool = True
    #: No command reaches the device while the fault lasts: it zeroes itself on its timeout.
    device_alone: bool = False
    #: Whether the cause ever goes (a bus that is gone stays gone).
    recovers: bool = True
    #: False: the answer is an event and a fallback, not the safe state.
    safe: bool = True
    backends: tuple[str, ...] = ("sim", "can")
    #: Something the test breaks itself at the fault's start (`BREAKS`).
    breaks: str | None = None
    #: Periods the threshold as read from the log may be off by (the heater check's window
    #: starts at its last response, up to a period from where the log shows the model's
    #: expectation passing `response_min_strain`).
    slack: int = 0

    def duration(self, backend: str) -> float:
        """How long the fault lasts on `backend` (s)."""
        d = self.duration_s
        return d if isinstance(d, float | int) else d[backend]


def _response(kind: str) -> Row:
    return Row(
        name=kind.replace("_", " "),
        code="no_response",
        faults=({"kind": kind},),
        actuator={},
        duration_s={"sim": 6.0, "can": 3.0},
        warm_s={"sim": 8.0, "can": 1.0},
        step=HEAT,
        cause_visible=False,  # not driven, the wire cannot be judged
        slack=1,
    )


ROWS = [
    Row("stale", "sensor_stale", ({"kind": "stale"},), threshold_s=STALE_S, from_reading=True),
    Row(
        "frozen sample",
        "sensor_frozen",
        ({"kind": "frozen"},),
        {"frozen_timeout_s": 0.1},
        threshold_s=0.1,
        from_reading=True,
    ),
    Row("NaN", "sensor_non_finite", ({"kind": "nan"},)),
    Row("spikes", "sensor_out_of_range", ({"kind": "spike", "every_n": 5},)),
    Row("slow read", "daq_error", ({"kind": "slow_read", "delay_s": 0.1},)),
    Row("read exception", "daq_error", ({"kind": "read_error"},)),
    Row("command failure", "daq_error", ({"kind": "command_error"},)),
    Row("clock jump", "sensor_clock_jump", ({"kind": "clock_jump", "jump_s": 1.0},)),
    Row("backwards clock", "sensor_clock_backwards", ({"kind": "clock_back", "jump_s": 1.0},)),
    Row("disconnect and reconnect", "daq_error", ({"kind": "disconnect"},), device_alone=True),
    _response("open_heater"),
    _response("loose_sensor"),
    Row(
        "resistance out of band",
        "resistance_out_of_band",
        ({"kind": "resistance", "value": 10.0},),
        {"resistance_min_ohm": 1.0, "resistance_max_ohm": 4.0},
        cause_visible=False,  # at zero current V/I is not measured
    ),
    Row(
        "measured over-temperature",
        "over_temperature",
        ({"kind": "over_temperature", "value": 200.0},),
    ),
    Row(
        "estimated over-temperature",
        "over_temperature",
        actuator={"temp_max_c": 70.0},  # the estimate cut at 70 - temp_margin_c
        step={"can": {"current_a": 0.45}},
        breaks="hot",
    ),
    Row(
        "EKF divergence",
        "model_diverged",
        ({"kind": "offset", "value": 0.065},),
        duration_s=2.5,
        warm_s={"sim": 8.0, "can": 1.0},
        safe=False,
    ),
    Row(
        "failed solve",
        "resistance_out_of_band",
        ({"kind": "resistance", "value": 1e10},),
        cause_visible=False,
    ),
    Row(
        "CAN bus-off",
        "daq_error",
        device_alone=True,
        recovers=False,
        backends=("can",),
        breaks="bus_off",
    ),
    Row(
        "garbage frames",
        "sensor_stale",
        threshold_s=STALE_S,
        from_reading=True,
        backends=("can",),
        breaks="garbage",
    ),
]

#: EKF divergence: this many rejected updates in a row (the core's default).
MAX_REJECTIONS = 50
#: The emulator's measurement frames per second.
FRAMES_PER_S = 100


def _bus_off(rig: Rig, row: Row) -> None:
    """The CAN bus goes away under the backend (its python-can bus shut down)."""
    rig.daq.inner._bus.shutdown()  # type: ignore[attr-defined]


def _garbage(rig: Rig, row: Row) -> None:
    """Every measurement frame garbled for the row's duration, and random frames besides."""
    assert rig.emulator is not None
    rig.emulator.corrupt(round(row.duration("can") * FRAMES_PER_S))
    rng = random.Random(5)
    ours = [m.frame_id for m in Codec().db.messages]
    for _ in range(50):
        fid = rng.choice([*ours, rng.randrange(0x800)])
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        rig.emulator.send_raw(can.Message(arbitration_id=fid, data=data, is_extended_id=False))


def _hot(rig: Rig, row: Row) -> None:
    """Nothing breaks: the wire is driven until its estimate passes the limit."""


BREAKS: dict[str, Callable[[Rig, Row], None]] = {
    "bus_off": _bus_off,
    "garbage": _garbage,
    "hot": _hot,
}


@dataclass
class Run:
    """What a row's run left: the log, period by period, and where things happened."""

    log: Periods
    rig: Rig
    #: The period the fault began in, the early clear (after it), the late clear.
    k_fault: int
    k_early: int | None
    k_late: int | None


def _cases() -> list[Any]:
    return [
        pytest.param(row, backend, id=f"{row.name}-{backend}")
        for row in ROWS
        for backend in row.backends
    ]


def _run(tmp_path: Path, row: Row, backend: str) -> Run:
    """Warm up, fault, wait for the safe state, clear too soon, outlast the fault, clear."""
    warm = row.warm_s[backend]
    duration = row.duration(backend)
    faults = [{**f, "start_s": warm, "duration_s": duration} for f in row.faults]
    actuator, reference = DRIVE[backend]
    actuator = {**actuator, **row.actuator}
    if row.code == "no_response":
        actuator["response_timeout_s"] = RESPONSE_S[backend]
    rig = build(tmp_path, backend, faults, actuator)
    try:
        rig.set(**reference)
        rig.run_to(warm)  # to the fault's start: the answer is looked for from there on
        rig.set(**row.step.get(backend, {}))
        if row.breaks is not None:
            BREAKS[row.breaks](rig, row)
        # In real time the period that ran into `warm` may have read with the fault on already.
        k_fault = next((k for k, a in enumerate(rig.active) if a), rig.k)
        answered = _answered(rig, row)
        rig.run_until(answered, limit_s=duration + 2.0)
        assert answered(), f"{row.name}: no answer in {rig.k - k_fault} periods"
        k_early = None
        if row.safe and row.cause_visible:
            k_early = rig.k
            assert not rig.clear("too soon")
        end = warm + duration + 0.2  # the fault over, the latch standing
        rig.run_for(max(end - rig.daq.elapsed(), 0.2))
        if row.breaks == "hot":  # its cause is the estimate: wait until it has cooled
            limit = rig.loop.limits[0].temperature_limit_c
            rig.run_until(lambda: rig.loop.state["w"].last["temperature_c"] < limit, 10.0)
        k_late = None
        if row.safe:
            k_late = rig.k
            assert rig.clear("fixed") == row.recovers
        rig.run_for(0.1)
    finally:
        log = rig.close()
    return Run(Periods.of(log), rig, k_fault, k_early, k_late)


def _answered(rig: Rig, row: Row) -> Callable[[], bool]:
    if row.safe:
        return lambda: rig.loop.state["w"].fault == row.code
    codes: list[str] = []
    rig.loop.log = _tee(rig.loop.log, codes)
    return lambda: row.code in codes


def _tee(log: Any, codes: list[str]) -> Any:
    """The loop's log, noting every event's code."""

    def out(topic: str, msg: Mapping[str, Any]) -> object:
        if topic == "/events":
            codes.append(str(msg["code"]))
        return log(topic, msg)

    return out


def _detection(run: Run, row: Row, backend: str) -> int:
    """The period in which the fault's detection threshold is passed, from the log."""
    p, k = run.log, run.k_fault
    if row.breaks == "hot":  # the estimate over its cut (temp_max_c - temp_margin_c)
        limit = run.rig.loop.limits[0].temperature_limit_c
        found = p.first(lambda j: p.state[j]["temperature_c"] > limit, k)
        assert found is not None
        return found
    if row.code == "no_response":
        return _response_detection(run, backend)
    if row.code == "model_diverged":  # the update refused for the MAX_REJECTIONS-th time running
        status = [c["ekf_status"] for c in p.control]
        run_of = 0
        for j in range(k, len(status)):
            run_of = run_of + 1 if status[j] == 2 else 0
            if run_of == MAX_REJECTIONS:
                return j
        raise AssertionError(f"never {MAX_REJECTIONS} updates refused in a row")
    if row.from_reading:  # passed on the loop's clock (in real time a late period moves it)
        at, last = run.rig.read_at, _last_reading(run, row)
        found = next((j for j in range(k, len(at)) if at[j] - at[last] > row.threshold_s), None)
        assert found is not None, f"{row.threshold_s} s never passed after period {last}"
        return found
    return k + math.ceil(row.threshold_s / TS - 1e-9)


def _last_reading(run: Run, row: Row) -> int:
    """The period that read the last reading that moved before the fault held it: from the
    period before the fault on, as long as the next one read a newer reading (a fault that
    begins between a period's read and its command makes that period the fault's, with a fresh
    reading). For a frozen sensor its values stop, for a stale one its time."""
    r = run.rig.readings
    frozen = row.code == "sensor_frozen"

    def moved(j: int) -> bool:
        (t0, v0), (t1, v1) = r[j - 1], r[j]
        return v1 != v0 if frozen else t1 != t0

    j = run.k_fault - 1
    while j + 1 < len(r) and moved(j + 1):
        j += 1
    return j


def _response_detection(run: Run, backend: str) -> int:
    """The heater check's threshold: from when the model, fed the logged commands, expects a
    change of at least `response_min_strain`, its timeout passed."""
    expect = HeatOnly(run.rig.model.read_text(), TS)
    applied = 0.0
    expected = []
    for c in run.log.control:
        expected.append(expect.step(applied))
        applied = c["command_a"]
    k = run.k_fault
    moved = next(j for j in range(k, len(expected)) if abs(expected[j] - expected[k]) >= 0.003)
    return moved + round(RESPONSE_S[backend] / TS) + 1


def _event_at(p: Periods, code: str, k: int) -> dict[str, Any]:
    found = [e for e in p.events if e["code"] == code and e["actuator"] == "w"]
    assert found, (code, [e["code"] for e in p.events])
    assert found[0]["t"] == p.state[k]["t"], (found[0], p.state[k]["t"])
    return found[0]


def _check_limits(p: Periods, backend: str) -> None:
    closed = DRIVE[backend][0]["mode"] != "open-loop"
    for c in p.control:
        u = c["command_a"]
        assert 0.0 <= u <= U_MAX, u
        assert not closed or u == 0.0 or u >= U_MIN - 1e-12, u


def _check_clears(run: Run, row: Row) -> None:
    p = run.log
    cleared = [e for e in p.events if e["code"] in ("clear_refused", "fault_latch_cleared")]
    expected = []
    if run.k_early is not None:
        expected.append(("clear_refused", "too soon"))
    if run.k_late is not None:
        expected.append(("fault_latch_cleared" if row.recovers else "clear_refused", "fixed"))
    assert [(e["code"], e["reason"]) for e in cleared] == expected
    for e in cleared:
        if e["code"] == "clear_refused":
            assert "cause is still present" in e["message"], e
    if run.k_late is not None and row.recovers:  # idle at zero, no fault, after the clear
        after = range(run.k_late, len(p.state))
        assert after and all(p.state[k]["fault"] == "none" for k in after)
        assert all(p.control[k]["command_a"] == 0.0 for k in after)


def _check_device(run: Run, row: Row, k_safe: int) -> int:
    """The emulated device: driven before the fault, at zero from the period after the safe
    state (its own heartbeat timeout where no command reaches it); the periods it took."""
    dev = run.rig.device_a
    assert dev[run.k_fault - 1] > 0.0
    # The zero sent in the safe period is at the device when the next one begins (the rig
    # waits for the device's thread to take what was sent: `DeviceEmulator.sync`); where
    # nothing reaches it, its own heartbeat timeout.
    lag = math.ceil(DEVICE_TIMEOUT_MS / 1000 / TS) + 1 if row.device_alone else 1
    zero = next(k for k in range(k_safe, len(dev)) if dev[k] == 0.0)
    assert zero <= k_safe + lag, (zero, k_safe, dev[k_safe : k_safe + lag + 2])
    assert all(d == 0.0 for d in dev[zero:]), dev[zero:]
    return zero - k_safe


@pytest.mark.parametrize("row,backend", _cases())
def test_fault_matrix(tmp_path: Path, row: Row, backend: str) -> None:
    run = _run(tmp_path, row, backend)
    p, k_fault = run.log, run.k_fault
    # Driven, without a fault, for the half second before the fault.
    before = range(k_fault - round(0.5 / TS), k_fault)
    assert all(p.state[k]["fault"] == "none" for k in before), [p.state[k]["fault"] for k in before]
    assert p.control[k_fault - 1]["command_a"] > 0.0
    _check_limits(p, backend)
    k_detect = _detection(run, row, backend)
    if not row.safe:
        _check_fallback(run, k_detect)
        return
    # The fault as logged (its event that period), and the safe state from then or the next
    # period (a failed command or the heater check show in the period whose output they judge).
    k_seen = p.first(lambda k: p.state[k]["fault"] == row.code, k_fault)
    k_safe = p.first(lambda k: p.safe(k, row.code), k_fault)
    assert k_seen is not None and k_safe is not None and k_safe <= k_seen + 1, (k_seen, k_safe)
    assert k_fault <= k_safe <= k_detect + 1 + row.slack, (k_fault, k_safe, k_detect)
    _event_at(p, row.code, k_seen)
    held = range(k_safe, run.k_late if run.k_late is not None else len(p.state))
    assert all(p.safe(k, row.code) for k in held), [p.state[k]["fault"] for k in held]
    _check_clears(run, row)
    if row.code == "daq_error" and row.recovers:
        assert any(e["code"] == "daq_recovered" for e in p.events)
    if row.name == "failed solve":  # the estimate never left the physical range
        assert all(15.0 < s["temperature_c"] < 150.0 for s in p.state)
    if row.name == "measured over-temperature":
        assert "measured temperature 200.0 C" in _event_at(p, row.code, k_seen)["message"]
    device = _check_device(run, row, k_safe) if backend == "can" else None
    print(
        f"MATRIX {row.name} | {backend} | pass | fault at {k_fault}, threshold {k_detect}, "
        f"safe {k_safe} ({k_safe - k_detect:+d} periods"
        + (f"; device zero {device} period(s) later" if device is not None else "")
        + ")"
    )


def _check_fallback(run: Run, k_detect: int) -> None:
    """EKF divergence: after `MAX_REJECTIONS` updates refused in a row (the offset reading's
    innovations), `model_diverged`: the adapted model falls back to the offline one, which
    starts the count afresh; control goes on, no fault."""
    p, k = run.log, run.k_fault
    found = [e for e in p.events if e["code"] == "model_diverged"]
    assert found and all("fell back to the offline NPM" in e["message"] for e in found)
    at = [next(j for j in range(k, len(p.state)) if p.state[j]["t"] == e["t"]) for e in found]
    assert k <= at[0] <= k_detect + 1, (k, at, k_detect)
    status = [c["ekf_status"] for c in p.control]
    for j in at:  # each after its own streak: the fallback restarted the count
        assert set(status[j - MAX_REJECTIONS + 1 : j + 1]) == {2}, (j, status[k : j + 1])
    assert all(b - a >= MAX_REJECTIONS for a, b in itertools.pairwise(at)), at
    assert all(s["fault"] == "none" for s in p.state[k:])
    print(f"MATRIX EKF divergence | {at[0] - k_detect:+d} periods | events at {at}")


def test_a_failed_solve_is_zero_current() -> None:
    # Where a failed MPC solve can still be provoked: the controller given a resistance whose
    # heat overflows the prediction (the loop no longer passes one on).
    ctl = _core.Controller(MODEL.read_text())
    out = ctl.step(0.03, 0.03, 1e300, True, math.nan)
    assert out["fault"] == "solve_failed" and out["command_a"] == 0.0


def test_the_daemon_level_rows_are_where_the_docstring_says() -> None:
    named = {
        test_daemon_log_failure: "test_a_stopped_log_is_said_and_safe_unless_told_otherwise",
        test_daemon_e2e: "test_set_track_mode_reload_and_stop_through_the_cli",
        test_daemon_latch: "test_a_fault_latches_survives_a_kill_and_is_cleared_by_a_person",
    }
    for module, name in named.items():
        assert callable(getattr(module, name, None)), (module, name)
