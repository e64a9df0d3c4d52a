"""Target `trajectory`: the `traj file` reader (`smactl.loop.trajectory.parse_trajectory` with a
path: `read_csv_file`, `Table.from_csv`) on a file of arbitrary bytes or CSV-ish text, and the
same file through the socket's `traj` request (`RequestValidator`), as a client would send it.

What must hold for any file: the only error is `TrajectoryError` (the request: `RefusalError`);
a table read is finite, its times strictly increasing from 0, at most `MAX_SAMPLES` rows; no
message repeats the file (each file carries canaries, a word and a number); no read hangs.

Inputs: bytes; CSV-ish text built from rows of numbers in every spelling `float()` knows and
some it does not (`nan`, `1e999`, `0x10`, `1_0`, Arabic-Indic and full-width digits),
separators, comments, headers; each with its byte-level mutants.
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from smactl.loop.control import RequestValidator
from smactl.loop.control.protocol import RefusalError
from smactl.loop.trajectory import MAX_SAMPLES, Table, TrajectoryError, parse_trajectory
from smactl_fuzz import protocol
from smactl_fuzz.harness import Target, canary_free, expect
from smactl_fuzz.mutate import batches, damage

CANARIES = protocol.CANARIES
_CELLS = (
    "0",
    "-0",
    "0.01",
    "1e-3",
    "nan",
    "inf",
    "-inf",
    "1e999",
    "0x10",
    "1_0",
    "\u0661\u0662",
    "\uff11",
    "",
    " ",
    "t",
    "value",
    protocol.CANARY_TEXT,
    protocol.CANARY_NUMBER,
)
_SEPARATORS = (",", ";", "\t", " ", ",,", ", ")


def _row() -> st.SearchStrategy[str]:
    cell = st.one_of(
        st.sampled_from(_CELLS), st.floats().map(repr), st.integers(-(10**6), 10**6).map(str)
    )
    return st.tuples(st.lists(cell, min_size=0, max_size=3), st.sampled_from(_SEPARATORS)).map(
        lambda p: p[1].join(p[0])
    )


def _csv() -> st.SearchStrategy[bytes]:
    """CSV-ish text: rows, comments, a header, a canary row among them."""
    line = st.one_of(_row(), _row().map(lambda r: r + " # note"), st.just("# comment"))
    return st.tuples(
        st.lists(line, max_size=12),
        st.integers(0, 12),
        st.sampled_from([f"1,{protocol.CANARY_NUMBER}", f"{protocol.CANARY_TEXT},1", ""]),
        st.sampled_from(["\n", "\r\n", "\r"]),
    ).map(lambda p: p[3].join([*p[0][: p[1]], p[2], *p[0][p[1] :]]).encode())


def _variant(data: bytes, rng: random.Random) -> bytes:
    out = damage(data, rng)
    roll = rng.random()
    if roll < 0.05:  # a longer table; rarely one past the row limit (a second to read)
        rows = rng.randint(10, 1000) if roll > 0.001 else MAX_SAMPLES + 1
        out += b"".join(b"%d,0.01\n" % (i + 1000) for i in range(rows))
    return out


def _table(t: Any) -> None:
    expect(isinstance(t, Table), f"not a table: {t!r}")
    expect(0 < len(t.times) <= MAX_SAMPLES, f"{len(t.times)} rows")
    expect(all(math.isfinite(x) for x in (*t.times, *t.points)), "non-finite sample")
    expect(t.times[0] >= 0, "negative first time")
    expect(all(b > a for a, b in zip(t.times, t.times[1:], strict=False)), "times not increasing")


def make_check(s: protocol.Setup) -> Any:
    """The check of one file's bytes (see the module doc), written beside `protocol`'s files."""
    path = Path(s.files[0]).parent / "traj.csv"
    validator = RequestValidator(s.config)

    def check(data: bytes) -> str:
        path.write_bytes(data)
        try:
            _table(parse_trajectory({"kind": "file", "path": str(path)}))
            outcome = "read"
        except TrajectoryError as err:
            canary_free(str(err).replace(str(path), "PATH"), CANARIES, "refusal")
            outcome = "refused"
        request = {"cmd": "traj", "actuator": "left", "kind": "file", "path": str(path)}
        try:
            validator.command(request)
        except RefusalError as err:
            canary_free(err.reason.replace(str(path), "PATH"), CANARIES, "request refusal")
        return outcome

    return check


def target() -> Target:
    """The `trajectory` target."""
    base = st.one_of(st.binary(max_size=300), _csv())
    return Target(
        name="trajectory",
        doc=__doc__ or "",
        strategy=lambda s: batches(base, _variant),
        make_check=make_check,
        setup=protocol.setup,
        slow_s=5.0,
    )
