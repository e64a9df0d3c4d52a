"""Target `model`: a model file through `smactl.model.files.load_model` (the core's
`Model.from_json`: the schema, the thermal parameters, both curve tables) and, when it loads,
a controller built on it (`_core.Controller`) stepped a few periods.

What must hold for any file: the only error of the loader is `ModelError`, of the controller
`SmactlError`; a file that is not JSON gets no word of it back (its canary); a controller on an
accepted model commands zero or a current within its limits, never NaN.

Inputs: the valid model file of the tests (`daemon_helpers.write_model`) with its numbers
scaled, mutated as a document (`mutate.mutate_doc`: non-finite and huge numbers, integers past
u64, wrong types, missing and unknown keys, curves dropped or added) or damaged byte by byte
(invalid UTF-8, cuts, deep brackets); and arbitrary bytes.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

from hypothesis import strategies as st

from daemon_helpers import write_model
from smactl import _core
from smactl.model.files import ModelError, identified_range, load_model
from smactl_fuzz.harness import Target, expect, load_file
from smactl_fuzz.mutate import batches, dumps, json_variant

CANARY = "hunter2canary"
U_MAX_A = 0.5  # the default controller settings' limit


@dataclass(frozen=True)
class Setup:
    """The folder the file is written in, and the valid model document."""

    folder: Path
    doc: dict[str, Any]


@contextmanager
def setup() -> Iterator[Setup]:
    """A temporary folder and the tests' valid model."""
    with TemporaryDirectory(prefix="smactl-fuzz-model-") as tmp:
        d = Path(tmp)
        yield Setup(d, json.loads(write_model(d / "valid.json").read_text()))


def _scaled(doc: dict[str, Any]) -> st.SearchStrategy[dict[str, Any]]:
    """The valid model with its thermal numbers and one curve's weights scaled (a model that
    loads, and may make a strange wire)."""

    def apply(p: tuple[str, float, int, float]) -> dict[str, Any]:
        key, k, curve, w = p
        out = json.loads(json.dumps(doc))
        out["thermal"][key] *= k
        weights = out["foa"]["curves"][curve % len(out["foa"]["curves"])]["weights"]
        out["foa"]["curves"][curve % len(out["foa"]["curves"])]["weights"] = [
            x * w for x in weights
        ]
        return out

    return st.tuples(
        st.sampled_from(sorted(doc["thermal"])),
        st.sampled_from([0.0, -1.0, 1e-9, 0.5, 2.0, 1e6, 1e300]),
        st.integers(0, 20),
        st.sampled_from([1.0, 0.0, -1.0, 1e3, 1e30, 1e300]),
    ).map(apply)


def _variant(data: bytes, rng: random.Random) -> bytes:
    return json_variant(data, rng, CANARY)


def _drive(text: str) -> str:
    """A controller on an accepted model, stepped: zero or a current in its limits."""
    try:
        ctrl = _core.Controller(text)
    except _core.SmactlError:
        return "accepted, controller refused"
    for k in range(6):
        out = ctrl.step(strain=0.02 if k % 2 else math.nan, setpoint=0.02, resistance_ohm=2.0)
        u = out["command_a"]
        expect(math.isfinite(u) and 0.0 <= u <= U_MAX_A, f"command {u!r} at step {k}")
    return "accepted, driven"


def make_check(s: Setup) -> Any:
    """The check of one file's bytes (see the module doc)."""
    path = s.folder / "model.json"

    def check(data: bytes) -> str:
        model = load_file(path, data, load_model, ModelError, CANARY)
        if model is None:
            return "refused"
        identified_range(model)
        return _drive(model.to_json())

    return check


def target() -> Target:
    """The `model` target."""

    def strategy(s: Setup) -> st.SearchStrategy[list[Any]]:
        base = st.one_of(
            st.just(s.doc).map(lambda d: dumps(d).encode()),
            _scaled(s.doc).map(lambda d: dumps(d).encode()),
            st.binary(max_size=300),
        )
        return batches(base, _variant)

    return Target(
        name="model", doc=__doc__ or "", strategy=strategy, make_check=make_check, setup=setup
    )
