"""Reading a log back: a linear scan from the start that needs no summary, so a log cut short by
a killed run reads up to its last complete chunk."""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader

from smactl.mcaplog.encoding import decode_message


@dataclass(frozen=True, slots=True)
class LoggedMessage:
    """One message read back: topic, log time (ns), decoded JSON."""

    topic: str
    log_time_ns: int
    data: dict[str, Any]


@dataclass(slots=True)
class LogContents:
    """Everything a linear scan of a log found. `complete` is False for a log cut short (a
    killed run): then `error` says where the scan stopped."""

    messages: list[LoggedMessage] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    schemas: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Each topic's schema name (a key of `schemas`; "" for a channel without a schema).
    topic_schemas: dict[str, str] = field(default_factory=dict)
    statistics: Statistics | None = None
    complete: bool = False
    error: str | None = None
    #: The file scanned.
    path: Path | None = None

    def topic(self, name: str) -> list[dict[str, Any]]:
        """The decoded messages of one topic, in file order."""
        return [m.data for m in self.messages if m.topic == name]


def _records(stream: IO[bytes], out: LogContents) -> Iterator[Any]:
    reader = StreamReader(stream, validate_crcs=True)
    try:
        yield from reader.records
        out.complete = True
    except Exception as err:  # end of a cut file, a truncated chunk...: the scan stops here
        out.error = f"{type(err).__name__}: {err}"


def read_log(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> LogContents:
    """Scan a log from the start, decoding everything up to the end or to the point where a
    killed run cut it (no summary needed). `topics` restricts the messages kept.

    A field its schema lists but a message leaves out (a value not known, SPEC section 6) reads
    back as None, so every message of a topic has the same keys."""
    wanted = set(topics) if topics is not None else None
    out = LogContents(path=Path(path))
    channels: dict[int, Channel] = {}
    fields: dict[int, tuple[str, ...]] = {}
    names: dict[int, str] = {}
    with open(path, "rb") as f:
        for rec in _records(f, out):
            if isinstance(rec, Schema):
                schema = json.loads(rec.data) if rec.data else {}
                out.schemas[rec.name] = schema
                names[rec.id] = rec.name
                fields[rec.id] = (
                    tuple(schema.get("properties", {})) if isinstance(schema, dict) else ()
                )
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                out.topic_schemas.setdefault(rec.topic, names.get(rec.schema_id, ""))
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                msg = decode_message(rec.data)
                if isinstance(msg, dict):
                    for key in fields.get(ch.schema_id, ()):
                        msg.setdefault(key, None)
                out.messages.append(LoggedMessage(ch.topic, rec.log_time, msg))
            elif isinstance(rec, Metadata):
                out.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                out.attachments[rec.name] = bytes(rec.data)
            elif isinstance(rec, Statistics):
                out.statistics = rec
    return out
