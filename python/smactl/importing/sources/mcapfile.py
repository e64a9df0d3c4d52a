"""MCAP files of other tools (json-encoded messages): a channel is a topic and the path of a
number in its messages (`pose.position.x`, `data[0]`); its times are the messages' log times
(ns, read as seconds) or a field of the same message (a number in `[time]`'s unit, or a ROS
stamp `{sec, nanosec}` read as seconds). A message without the field, or with null there, is
an invalid sample."""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from smactl.importing.errors import ImportDataError
from smactl.importing.sources.columns import Samples, listing
from smactl.mcaplog import decode_message
from smactl.progress import Phase

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


@dataclass(frozen=True)
class FieldRequest:
    """One channel of an MCAP file: its topic, the value's path and the time's (None: the
    log time)."""

    topic: str
    field: str
    time: str | None


def _path(text: str) -> list[str | int]:
    return [m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _PART.finditer(text)]


def _get(msg: Any, path: list[str | int]) -> Any:
    for part in path:
        if isinstance(part, int):
            if not isinstance(msg, list) or part >= len(msg):
                return None
            msg = msg[part]
        else:
            if not isinstance(msg, dict):
                return None
            msg = msg.get(part)
    return msg


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return math.nan
    return float(v)


#: The (seconds, nanoseconds) keys of a ROS time stamp (ROS 2, then ROS 1).
_STAMP_KEYS = (("sec", "nanosec"), ("secs", "nsecs"))


def _stamp(v: Any) -> float:
    """A time field: a number, or a ROS stamp `{sec, nanosec}` (`{secs, nsecs}`) as seconds."""
    if isinstance(v, dict):
        for s_key, ns_key in _STAMP_KEYS:
            if s_key in v and ns_key in v:
                return _number(v[s_key]) + _number(v[ns_key]) * 1e-9
        return math.nan
    return _number(v)


def _topics(path: Path) -> dict[str, tuple[str, int]]:
    """topic -> (message encoding, message count), from the summary (or a scan)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is not None:
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            return {
                ch.topic: (ch.message_encoding, counts.get(cid, 0))
                for cid, ch in summary.channels.items()
            }
        out: dict[str, tuple[str, int]] = {}
        for _, ch, _ in reader.iter_messages():
            enc, n = out.get(ch.topic, (ch.message_encoding, 0))
            out[ch.topic] = (enc, n + 1)
        return out


def read_mcap(
    path: Path, requests: dict[str, FieldRequest], progress: bool = False
) -> dict[str, Samples]:
    """The samples of each requested channel (keyed as `requests`)."""
    try:
        topics = _topics(path)
    except (McapError, OSError, ValueError, KeyError, EOFError, struct.error) as e:
        raise ImportDataError(f"{path}: not a readable MCAP file: {e}") from e
    held = [f"{t} ({enc}, {n} messages)" for t, (enc, n) in sorted(topics.items())]
    for req in requests.values():
        if req.topic not in topics:
            raise ImportDataError(
                f"{path}: no topic {req.topic!r}; the file holds {len(held)} topic(s): "
                f"{listing(held)}"
            )
        if topics[req.topic][0] != "json":
            raise ImportDataError(
                f"{path}: topic {req.topic!r} is encoded as {topics[req.topic][0]!r}; only json "
                "messages can be imported (convert the others first)"
            )
    wanted = sorted({r.topic for r in requests.values()})
    total = sum(topics[t][1] for t in wanted)
    rows: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in requests}
    paths = {k: (_path(r.field), _path(r.time) if r.time else None) for k, r in requests.items()}
    by_topic: dict[str, list[str]] = {}
    for k, r in requests.items():
        by_topic.setdefault(r.topic, []).append(k)
    first: dict[str, Any] = {}
    ros_stamps: set[str] = set()  # the channels whose time field is a ROS stamp (seconds)
    bar = Phase(path.name, total, "msg", enabled=progress)
    try:
        with open(path, "rb") as f, bar:
            for _, channel, message in make_reader(f).iter_messages(topics=wanted):
                bar.advance(1)
                try:
                    msg = decode_message(message.data)
                except ValueError:
                    msg = None
                first.setdefault(channel.topic, msg)
                for k in by_topic[channel.topic]:
                    vpath, tpath = paths[k]
                    if tpath is None:
                        stamp = message.log_time * 1e-9
                    else:
                        field = _get(msg, tpath)
                        stamp = _stamp(field)
                        if isinstance(field, dict):
                            ros_stamps.add(k)
                    if math.isfinite(stamp):
                        rows[k][0].append(stamp)
                        rows[k][1].append(_number(_get(msg, vpath)))
    except (McapError, OSError, ValueError, KeyError, EOFError, struct.error) as e:  # damage
        raise ImportDataError(f"{path}: a damaged MCAP file: {type(e).__name__}: {e}") from e
    out = {}
    for k, req in requests.items():
        t = np.array(rows[k][0], dtype=np.float64)
        v = np.array(rows[k][1], dtype=np.float64)
        if not np.any(np.isfinite(v)):
            keys = sorted(first[req.topic]) if isinstance(first.get(req.topic), dict) else []
            raise ImportDataError(
                f"{path}: topic {req.topic!r} has no number at {req.field!r}"
                + (f" (nor a time at {req.time!r})" if req.time and not t.size else "")
                + f"; its messages hold: {listing(keys)}"
            )
        where = f"{req.field!r} of {req.topic} in {path}"
        out[k] = Samples(t, v, where, seconds=req.time is None or k in ros_stamps)
    return out
