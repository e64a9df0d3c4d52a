"""A logged message to and from JSON bytes: a missing value (None, or a non-finite number: JSON
has no nan) is left out of its message; inside arrays a non-finite number is written as `null`;
NumPy values are written as plain ones."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import orjson


def _finite(obj: Any) -> Any:
    """Copy of `obj` with non-finite floats as None, NumPy values as plain Python, and a lone
    surrogate in a string (JSON text can carry `"\\udf72"`, UTF-8 cannot) as its escape."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, str):
        return obj.encode("utf-8", "backslashreplace").decode("utf-8")
    if isinstance(obj, Mapping):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):  # NumPy scalars and arrays
        return _finite(obj.tolist())
    return obj


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and not math.isfinite(v))


def _present(msg: Mapping[str, Any]) -> Mapping[str, Any]:
    """`msg` without its missing values (None, non-finite numbers)."""
    if any(map(_missing, msg.values())):
        return {k: v for k, v in msg.items() if not _missing(v)}
    return msg


def encode_message(msg: Mapping[str, Any]) -> bytes:
    """A message as compact JSON, missing values left out (module doc), non-finite numbers in
    arrays as null and NumPy values as plain ones (orjson: the logs' hot path, a third of the
    cost of the standard library's encoder). TypeError for a value JSON has no form for."""
    msg = _present(msg)
    try:
        return orjson.dumps(msg, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:  # non-str keys, NumPy values, lone surrogates orjson does not take
        return orjson.dumps(_present(_finite(msg)))


def decode_message(data: bytes | memoryview) -> Any:
    """A logged JSON message back as Python values (ValueError if it is not JSON)."""
    return orjson.loads(data)
