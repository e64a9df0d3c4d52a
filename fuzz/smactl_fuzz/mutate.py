"""Grammar-aware mutation, shared by the targets: a valid document (a request, a model file,
a config) with some of its values replaced by hostile ones, keys removed, added or renamed,
then written out as text and perhaps damaged byte by byte.

Hypothesis draws the valid documents (its strategies, biased to boundary values) and a seeded
`random.Random`; the mutations here use that generator, so one drawn document gives a batch of
mutants at the cost of the product's check alone (`batches`): drawing is what costs, about
5 ms an example on this machine against tens of microseconds for a mutation.

`WEIRD` are the values that broke parsers before (issue 17): non-finite and huge numbers,
integers of thousands of digits, deep nesting, empty and control-character strings, wrong
types.
"""

from __future__ import annotations

import copy
import json
import math
import random
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from hypothesis import strategies as st

T = TypeVar("T")

#: Numbers at the edges: overflow, underflow, signed zero, the int64 and float limits.
EDGE_NUMBERS: tuple[float | int, ...] = (
    0,
    -0.0,
    1,
    -1,
    0.5,
    1e-300,
    -1e-300,
    5e-324,
    1e300,
    -1e300,
    1.7976931348623157e308,
    math.inf,
    -math.inf,
    math.nan,
    2**31,
    2**53 + 1,
    2**63,
    -(2**63) - 1,
    2**64,
    10**30,
)


def _nested(depth: int) -> Any:
    out: Any = 0
    for i in range(depth):
        out = [out] if i % 3 else {"k": out}
    return out


#: Hostile values of every type (JSON and TOML can carry them all, NaN as Python writes it).
WEIRD: tuple[Any, ...] = (
    *EDGE_NUMBERS,
    10**400,
    -(10**4299),
    int("9" * 4000) * 10**1000,  # 5,000 digits: past Python's parsing limit
    True,
    False,
    None,
    "",
    " ",
    "\x00",
    "nan",
    "inf",
    "1e999",
    "-",
    "\u202e",
    "~nosuchuser/x",
    "/sys/kernel/x",
    "a" * 300,
    [],
    [1.0, math.nan],
    [[1, 2], [3]],
    {},
    {"": 1},
    _nested(3),
    _nested(60),
    _nested(300),
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path into a JSON-like document (object keys and list indices), 12 deep at most."""
    out = [prefix]
    if len(prefix) >= 12:
        return out
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:8]):  # a few elements of long lists are enough
            out += _paths(v, (*prefix, i))
    return out


def _edit(doc: Any, path: tuple[Any, ...], op: str, value: Any, key: str) -> Any:
    """`doc` with one edit at `path`: set the value, delete it, add a key beside it, or
    rename it."""
    if not path:
        return value if op == "set" else doc
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if op == "set":
        parent[last] = value
    elif op == "delete":
        del parent[last]
    elif op == "add" and isinstance(parent, dict):
        parent[key] = value
    elif op == "add" and isinstance(parent, list):
        parent.insert(last, value)
    elif op == "rename" and isinstance(parent, dict):
        parent[key] = parent.pop(last)
    return doc


_OPS = ("set", "set", "set", "delete", "add", "rename")
_KEYS = ("bogus", "", "id", "cmd", "x" * 70, "\x00")


def mutate_doc(doc: Any, rng: random.Random, values: tuple[Any, ...] = WEIRD) -> Any:
    """A copy of `doc` with 1 to 4 edits at random places; `values`: what a value may become
    (besides a random float or integer)."""
    out = copy.deepcopy(doc)
    for _ in range(rng.randint(1, 4)):
        path = rng.choice(_paths(out))
        roll = rng.random()
        if roll < 0.15:
            value: Any = float(f"{rng.uniform(-10, 10):.6f}e{rng.randint(-330, 310)}")
        elif roll < 0.25:
            value = rng.randint(-(2**70), 2**70)
        else:
            value = rng.choice(values)
            if isinstance(value, list | dict):
                value = copy.deepcopy(value)  # the pool's own objects stay as they are
        out = _edit(out, path, rng.choice(_OPS), value, rng.choice(_KEYS))
    return out


def dumps(doc: Any) -> str:
    """JSON text, NaN and Infinity included (as Python writes them), and integers of any
    length (Python's limit lifted for the writing only)."""
    limit = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        return json.dumps(doc, allow_nan=True)
    finally:
        sys.set_int_max_str_digits(limit)


_INSERTS = (b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x00", b'"', b",", b"\n", b"\r")
_RUNS = (b"[", b"{", b"9", b"-", b"1e9", b'"')


def damage(data: bytes, rng: random.Random) -> bytes:
    """`data` with 1 to 3 byte-level edits: a flipped bit, a byte inserted or deleted, a cut,
    a duplicated slice, invalid UTF-8, a run of brackets or digits."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        if not out:
            break
        i = rng.randrange(len(out))
        op = rng.randrange(7)
        if op == 0:
            out[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            out.insert(i, rng.randrange(256))
        elif op == 2:
            del out[i]
        elif op == 3:
            del out[i:]
        elif op == 4:
            out[i:i] = out[i : rng.randint(i, len(out))]
        elif op == 5:
            out[i:i] = rng.choice(_INSERTS)
        else:
            out[i:i] = rng.choice(_RUNS) * rng.randint(1, 5000)
    return bytes(out)


#: Inputs per drawn example (see the module doc).
BATCH = 16


def batches(
    base: st.SearchStrategy[T], variant: Callable[[T, random.Random], Any]
) -> st.SearchStrategy[list[Any]]:
    """Lists of `BATCH` inputs: a drawn `base` input and `BATCH - 1` variants of it made by
    `variant(base, rng)`."""

    def expand(pair: tuple[T, int]) -> list[Any]:
        x, seed = pair
        rng = random.Random(seed)  # a plain one: hypothesis's own draws per call, slowly
        return [x, *(variant(x, rng) for _ in range(BATCH - 1))]

    return st.tuples(base, st.integers(0, 2**64 - 1)).map(expand)


def finite(x: Any) -> bool:
    """Whether `x` is a finite number (bools excluded)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def json_variant(data: bytes, rng: random.Random, canary: str) -> bytes:
    """A variant of a JSON file's bytes: damaged bytes where they are not JSON; else, a tenth
    of the time the `canary` prepended to damaged bytes (a refusal must not quote it), the
    document mutated, and damaged as well a fifth of the time."""
    try:
        doc = json.loads(data)
    except (ValueError, RecursionError):
        return damage(data, rng)
    roll = rng.random()
    if roll < 0.1:
        return canary.encode() + damage(data, rng)
    out = dumps(mutate_doc(doc, rng)).encode()
    return damage(out, rng) if roll < 0.3 else out
