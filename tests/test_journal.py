"""The daemon's journal lines (`smactl.loop.daemon.journal`): one per accepted command and per
fault, none for queries, bounded per second."""

from __future__ import annotations

from smactl.loop.control.commands import RequestRecord
from smactl.loop.daemon.journal import MAX_QUOTED, Journal


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _journal(per_s: int = 10) -> tuple[Journal, list[str], Clock]:
    lines: list[str] = []
    clock = Clock()
    return Journal(lines.append, per_s=per_s, clock=clock), lines, clock


def test_accepted_commands_and_faults_only():
    j, lines, _ = _journal()
    j.command(RequestRecord('{"cmd": "set", "strain": 0.02}', True, None, 1, "set"))
    j.command(RequestRecord('{"cmd": "set", "strain": 9}', False, "out of range", 2, "set"))
    j.command(RequestRecord('{"cmd": "status"}', True, None, 3, "status"))
    j.command(RequestRecord("garbage", False, "not JSON", None, None))
    j.event({"code": "sensor_stale", "actuator": "w", "message": "last reading 0.2 s old"})
    j.event({"code": "mode_changed", "actuator": "w", "message": "mode mpc -> pid"})
    j.event({"code": "daq_error", "actuator": None, "message": "read failed"})
    assert lines == [
        'command set: {"cmd": "set", "strain": 0.02}',
        "fault sensor_stale on w: last reading 0.2 s old",
        "fault daq_error on the DAQ: read failed",
    ]


def test_a_long_request_is_cut_and_a_flood_is_counted():
    j, lines, clock = _journal(per_s=3)
    big = '{"cmd": "traj", "samples": [' + "[0, 0.01], " * 10_000 + "[1, 0.02]]}"
    j.command(RequestRecord(big, True, None, 1, "traj"))
    assert len(lines[0]) < MAX_QUOTED + 60 and f"({len(big)} bytes)" in lines[0]
    for _ in range(10):
        j.command(RequestRecord('{"cmd": "stop"}', True, None, 2, "stop"))
    assert len(lines) == 3  # this second's budget
    clock.t += 1.0
    j.event({"code": "over_temperature", "actuator": "w", "message": "hot"})
    assert lines[3:] == [
        "(8 more command/fault line(s) left out)",
        "fault over_temperature on w: hot",
    ]
