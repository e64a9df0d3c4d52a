"""Target `importing`: a mapping file and the CSV recording it names through `smactl import`
(`load_mapping`, then `import_plan`: reading, resampling, writing the logs).

What must hold for any pair: the only errors are `ConfigError` (the mapping: each problem a
key, a value and a reason) and `ImportDataError` (the recording), both printable; a mapping that
is not TOML gets no word of it back (its canary); an import that succeeds writes a log per
record of at least two periods; nothing hangs.

Inputs: mappings built from the schema's own keys (top level, `[time]`, `[input]`, `[output]`,
`[current]`, `[[record]]` with its overrides), each key with a plausible value, naming a valid
CSV, a MAT file, a missing file or the mapping itself; then mutated as documents or damaged
byte by byte; and the CSV itself damaged byte by byte (cut rows, bad cells, a wrong delimiter,
invalid UTF-8).
"""

from __future__ import annotations

import random
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np
from hypothesis import strategies as st

from smactl.config import ConfigError, Problem
from smactl.importing import ImportDataError, import_plan, load_mapping
from smactl.importing.mapping import InputSpec, OutputSpec, TimeSpec
from smactl_fuzz.config import toml_text
from smactl_fuzz.harness import Target, canary_free, expect
from smactl_fuzz.mutate import WEIRD, batches, damage, mutate_doc

CANARY = "hunter2canary"


def _csv_bytes() -> bytes:
    t = np.arange(300) * 1e-3
    rows = ["t,u,y,i"] + [
        f"{a:.3f},{0.1 + 0.05 * np.sin(9 * a):.4f},{0.04 - 0.01 * np.sin(7 * a):.5f},0.2" for a in t
    ]
    return ("\n".join(rows) + "\n").encode()


@contextmanager
def setup() -> Iterator[Path]:
    """A temporary folder with a valid CSV (`rec.csv`) and a MAT file (`rec.mat`)."""
    from scipy.io import savemat

    t = np.arange(300) * 1e-3
    with TemporaryDirectory(prefix="smactl-fuzz-imp-") as tmp:
        (Path(tmp) / "rec.csv").write_bytes(_csv_bytes())
        savemat(Path(tmp) / "rec.mat", {"run": {"t": t, "u": np.full(300, 0.1), "y": np.sin(t)}})
        yield Path(tmp)


_PLAUSIBLE: dict[str, st.SearchStrategy[Any]] = {
    "column": st.sampled_from(["t", "u", "y", "i", "run.t", "nope", ""]),
    "time": st.sampled_from(["t", "y", "nope"]),
    "unit": st.sampled_from(["s", "ms", "fraction", "%", "mA", "A", "mm", "V", "yards"]),
    "time_unit": st.sampled_from(["s", "ms", "ns", "h"]),
    "kind": st.sampled_from(["current", "voltage", "pwm", "power", "heat"]),
    "quantity": st.sampled_from(["strain", "position", "voltage", "force"]),
    "zero": st.sampled_from(["none", "first", "window", "mean"]),
    "zero_window_s": st.lists(st.floats(-1.0, 1.0), min_size=0, max_size=3),
    "window_s": st.lists(st.floats(-1.0, 1.0), min_size=0, max_size=3),
    "sign": st.sampled_from([1, -1, 0, 2]),
    "file": st.sampled_from(["rec.csv", "rec.mat", "nosuch.csv", "map.toml", ".", "rec.pq"]),
    "format": st.sampled_from(["csv", "tsv", "mat", "parquet", "mcap", "xls"]),
    "group": st.sampled_from(["run", "nope"]),
    "delimiter": st.sampled_from([",", "\t", ";", ",,"]),
    "name": st.sampled_from(["r1", "r2", "bad name", ""]),
    "held_out": st.booleans(),
    "actuator": st.sampled_from(["wire", "a/b"]),
    "period_s": st.floats(1e-3, 1.0),
    "skip_rows": st.integers(-1, 400),
    "encoding": st.sampled_from(["utf-8", "latin-1", "utf-16", "rot13", "nope"]),
}


def _table(keys: list[str], required: dict[str, Any]) -> st.SearchStrategy[dict[str, Any]]:
    return st.sets(st.sampled_from(keys), max_size=2).flatmap(
        lambda chosen: st.fixed_dictionaries(
            {k: _PLAUSIBLE.get(k, st.floats(-1.0, 2.0)) for k in chosen}
        ).map(lambda d: {**required, **d})
    )


def documents() -> st.SearchStrategy[dict[str, Any]]:
    """Mapping documents from the schema's keys (before mutation)."""
    record = _table(
        [
            "name",
            "file",
            "format",
            "held_out",
            "window_s",
            "group",
            "delimiter",
            "skip_rows",
            "encoding",
        ],
        {"name": "r1", "file": "rec.csv"},
    )
    return st.fixed_dictionaries(
        {
            "time": _table(list(TimeSpec.model_fields), {"column": "t"}),
            "input": _table(
                list(InputSpec.model_fields), {"column": "u", "kind": "pwm", "unit": "fraction"}
            ),
            "output": _table(
                list(OutputSpec.model_fields),
                {"column": "y", "quantity": "strain", "unit": "fraction"},
            ),
            "record": st.lists(record, min_size=1, max_size=2),
        },
        optional={
            "period_s": _PLAUSIBLE["period_s"],
            "current": st.just({"column": "i"}),
            "actuator": _PLAUSIBLE["actuator"],
        },
    )


def _variant(pair: tuple[bytes, bytes], rng: random.Random) -> tuple[bytes, bytes]:
    mapping, csv = pair
    roll = rng.random()
    if roll < 0.25:
        return mapping, damage(csv, rng)
    if roll < 0.35:
        return damage(mapping, rng) + f"\n# {CANARY}\n{CANARY} = ".encode(), csv
    try:
        doc = tomllib.loads(mapping.decode())
    except (ValueError, RecursionError):
        return damage(mapping, rng), csv
    out = toml_text(mutate_doc(doc, rng, WEIRD)).encode()
    return (damage(out, rng) if roll < 0.5 else out), csv


def make_check(folder: Path) -> Any:
    """The check of one (mapping, CSV) pair (see the module doc)."""
    path = folder / "map.toml"

    def check(pair: tuple[bytes, bytes]) -> str:
        mapping, csv = pair
        path.write_bytes(mapping)
        (folder / "rec.csv").write_bytes(csv)
        try:
            plan = load_mapping(path)
        except ConfigError as err:
            expect(bool(err.problems), "ConfigError without problems")
            for p in err.problems:
                expect(isinstance(p, Problem), f"not a Problem: {p!r}")
            try:
                tomllib.loads(mapping.decode())
            except (ValueError, RecursionError):
                canary_free(str(err), (CANARY,), "refusal of a non-TOML mapping")
            return "mapping refused"
        try:
            results = import_plan(plan, folder / "out", force=True)
        except ImportDataError as err:
            expect(bool(str(err)), "ImportDataError without a message")
            return "recording refused"
        for r in results:
            expect(r.path.is_file(), f"no log at {r.path}")
            expect(r.summary["periods"] >= 2, f"a log of {r.summary['periods']} periods")
        return "imported"

    return check


def _inputs(folder: Path) -> st.SearchStrategy[list[Any]]:
    """Batches of (mapping, CSV) pairs: a drawn mapping and the valid CSV, then variants."""
    del folder  # the check writes both files there
    return batches(documents().map(lambda d: (toml_text(d).encode(), _csv_bytes())), _variant)


def target() -> Target:
    """The `importing` target."""
    return Target("importing", __doc__ or "", _inputs, make_check, setup, slow_s=5.0)
