"""The control protocol's wire format (docs/protocol.md): JSON lines over a Unix socket.

A request line is decoded here (UTF-8, JSON, an object, a usable `id`) and every reply line is
encoded here; what a request means is `requests`. The limits of a line and of the server are
here too, so the server, the client and the CLI share them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

#: Largest request line accepted (bytes, newline excluded).
MAX_REQUEST_BYTES = 64 * 1024
#: Concurrent client connections served.
MAX_CLIENTS = 16
#: Connections beyond MAX_CLIENTS, served `status` and `stop` only (operators always get in).
RESERVED_CLIENTS = 8
#: Seconds without a request after which a client in a reserved slot is closed.
RESERVED_WAIT_S = 1.0
#: Seconds without a request after which a client gives its slot to a newcomer when all are
#: taken (a client is closed anyway after the configured `[daemon] socket_idle_s`).
EVICT_IDLE_S = 5.0
#: Request lines of one client answered per turn of the server's loop (a flooder waits).
LINES_PER_TURN = 8
#: Unsent reply bytes tolerated for a client that does not read its replies.
MAX_PENDING_REPLY_BYTES = 1 << 20
#: The request log keeps this much of each request line.
MAX_LOGGED_REQUEST = 4096
#: Deepest nesting of arrays and objects in a request (a `file` trajectory's samples need 3).
MAX_NESTING = 16
#: Longest integer in a request, in digits (Python refuses to parse more than 4300).
MAX_INT_DIGITS = 100
#: Every `cmd` the server knows.
COMMANDS = ("set", "traj", "mode", "pid", "status", "stop", "reload", "clear")
#: The PID gains a `pid` request may change (the settings' own terms; the period and the
#: current bounds are the controller's).
PID_GAINS = ("kp", "ti", "td", "n_filter", "tt")
#: Longest `reason` of a `clear` (characters).
MAX_REASON_CHARS = 256


class ControlError(RuntimeError):
    """The socket cannot be served or reached (another daemon, bad path, no daemon)."""


class RefusedError(ControlError):
    """The daemon refused a request; `reason` says why."""

    def __init__(self, reason: str, reply: Mapping[str, Any] | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.reply = dict(reply or {})


class RefusalError(Exception):
    """A request the server refuses; `reason` is the reply's."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """An object's pairs -> a dict; a key given twice is refused (else the last one would win
    silently, and a reviewer of the log would read the other)."""
    obj: dict[str, Any] = {}
    for key, value in pairs:
        if key in obj:
            raise RefusalError(f"request has a duplicate key {key!r}")
        obj[key] = value
    return obj


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise RefusalError(f"request has an integer of more than {MAX_INT_DIGITS} digits")
    return int(text)


def _nesting(obj: Any) -> int:
    """The depth of `obj`'s arrays and objects (iterative: the point is a bounded stack)."""
    deepest, todo = 0, [(obj, 1)]
    while todo:
        item, depth = todo.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth)
            todo.extend((child, depth + 1) for child in item)
    return deepest


def _parse(text: str) -> Any:
    """JSON text -> a value; `RefusalError` for what `json.loads` would parse unsafely or not
    at all: a duplicate key, a huge integer, nesting too deep for the parser's recursion."""
    try:
        obj = json.loads(text, object_pairs_hook=_unique_keys, parse_int=_bounded_int)
    except json.JSONDecodeError as err:
        raise RefusalError(f"request is not valid JSON: {err.msg} at column {err.colno}") from err
    except RecursionError as err:
        raise RefusalError(f"request nested deeper than {MAX_NESTING} levels") from err
    if _nesting(obj) > MAX_NESTING:
        raise RefusalError(f"request nested deeper than {MAX_NESTING} levels")
    return obj


def decode_request(line: bytes) -> tuple[dict[str, Any], int | str | None, str | None]:
    """One request line -> (the object, its id, its cmd if a string); `RefusalError` says why a line
    is not a request. The id and cmd come back so that a later refusal can carry them."""
    try:
        obj = _parse(line.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise RefusalError("request is not UTF-8") from err
    if not isinstance(obj, dict):
        raise RefusalError("request must be a JSON object")
    raw_id = obj.get("id")
    if raw_id is not None and (
        isinstance(raw_id, bool)
        or not isinstance(raw_id, int | str)
        or (isinstance(raw_id, str) and len(raw_id) > 64)
    ):
        raise RefusalError("id: must be an integer or a string of at most 64 characters")
    cmd = obj.get("cmd") if isinstance(obj.get("cmd"), str) else None
    return obj, raw_id, cmd


def request_text(line: bytes) -> str:
    """The start of a request line as the `/commands` log keeps it (bad UTF-8 replaced)."""
    return line[:MAX_LOGGED_REQUEST].decode("utf-8", errors="replace")


def _clean(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def reply(rid: int | str | None, ok: bool, **fields: Any) -> bytes:
    """One reply line, `{"id", "ok", **fields}`; a non-finite number is sent as null."""
    body: dict[str, Any] = {"id": rid, "ok": ok, **fields}
    try:
        text = json.dumps(body, allow_nan=False, separators=(",", ":"))
    except ValueError:
        text = json.dumps(_clean(body), allow_nan=False, separators=(",", ":"))
    return text.encode() + b"\n"
