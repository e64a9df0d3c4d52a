"""The daemon tests' checks of a daemon's MCAP log (shared by `test_daemon_e2e`, `test_daemon_can`,
`test_daemon_sensors`, `test_daemon_plugins`, `test_daq_replay`): the one log in a folder, every
message valid against smactl's schemas, the attachments, the events."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from smactl.mcaplog import SCHEMAS, validate_log, validate_message


def only_log(log_dir: Path) -> Path:
    logs = sorted(log_dir.glob("*.mcap"))
    assert len(logs) == 1, logs
    return logs[0]


def validate_all(contents: Any) -> None:
    """The log's schemas are smactl's, and every message in the file validates against its
    topic's (as written: `read_log` gives a left-out field back as None)."""
    assert contents.schemas
    for title, schema in contents.schemas.items():
        assert schema == SCHEMAS[title], title
    for m in contents.messages:
        written = {k: v for k, v in m.data.items() if v is not None}
        validate_message(m.topic, written)
    if contents.complete:  # a killed run's log cannot be indexed: the scan above is all of it
        assert contents.path is not None
        assert validate_log(contents.path) == len(contents.messages)


def attachments(path: Path) -> list[tuple[str, bytes]]:
    """(name, data) of every attachment, through the mcap library's indexed reader."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(a.name, bytes(a.data)) for a in reader.iter_attachments()]


def events(contents: Any, code: str | None = None, actuator: str | None = None) -> list[dict]:
    out = contents.topic("/events")
    if code is not None:
        out = [e for e in out if e["code"] == code]
    if actuator is not None:
        out = [e for e in out if e["actuator"] == actuator]
    return out
