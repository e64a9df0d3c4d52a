"""Target `config`: a TOML config file through `smactl.config.load_config` and, when it loads,
the whole of `smactl config check` (`smactl.loop.daemon.prepare.check`: the backend, every
actuator's model and controller settings in the core, the system checks).

What must hold for any file: the only error is `ConfigError`, each of its problems a key, a
value and a reason, and its message printable; a file that is not TOML at all gets no word of
it back (its canary); no check hangs.

Inputs: configs built from the schema's own keys (`[daemon]`, `[daq]`, `[[actuator]]` with its
`mpc`/`ekf`/`pid` tables, `[[sensor]]`), each key with a plausible value of its type; then
mutated as a document (wrong types, non-finite and huge numbers, deep arrays, dates, missing and
unknown keys) and written out as TOML, or damaged byte by byte; and arbitrary bytes.
"""

from __future__ import annotations

import datetime
import json
import math
import random
import sys
import tomllib
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

from hypothesis import strategies as st

from daemon_helpers import write_model
from smactl.config import ConfigError, Problem, load_config
from smactl.config.modes import MODES
from smactl.config.schema import ActuatorConfig, DaemonConfig, DaqConfig, SensorConfig
from smactl.loop.daemon.prepare import check as config_check
from smactl_fuzz.harness import Target, canary_free, expect
from smactl_fuzz.mutate import WEIRD, batches, damage, mutate_doc

CANARY = "hunter2canary"
#: Values a config key may take besides `mutate.WEIRD`: TOML's dates and times, backend names.
CONFIG_VALUES = (
    *WEIRD,
    datetime.date(2020, 1, 1),
    datetime.time(12, 0),
    datetime.datetime(2020, 1, 1, 12, 0, tzinfo=datetime.UTC),
    "smactl.daq.sim:SimBackend",
    "nosuch.module:Backend",
    "os:path",
    "can",
    "replay",
    "sim",
)


@dataclass(frozen=True)
class Setup:
    """The folder the config is written in, and a valid model file there."""

    folder: Path
    model: Path


@contextmanager
def setup() -> Iterator[Setup]:
    """A temporary folder with a model file."""
    with TemporaryDirectory(prefix="smactl-fuzz-cfg-") as tmp:
        d = Path(tmp)
        (d / "logs").mkdir()
        yield Setup(d, write_model(d / "model.json"))


def _plausible(s: Setup) -> dict[str, st.SearchStrategy[Any]]:
    """A plausible value per key of the schema (a key not named here: any float)."""
    path = st.sampled_from([str(s.folder / "logs"), str(s.folder / "x" / "y"), "logs", "~/x"])
    small = st.floats(-1.0, 2.0)
    core = st.dictionaries(
        st.sampled_from(["preset", "n2", "nu", "lambda", "max_iter", "enabled", "q", "kp", "ki"]),
        st.one_of(st.integers(-5, 100), small, st.booleans(), st.sampled_from(["thesis", "x"])),
        max_size=3,
    )
    return {
        "period_s": st.floats(1e-3, 1.0),
        "socket": st.sampled_from([str(s.folder / "s.sock"), "s.sock", "/sys/s.sock"]),
        "socket_idle_s": st.floats(1.0, 3600.0),
        "log_dir": path,
        "state_dir": path,
        "log_queue": st.integers(0, 10**6),
        "self_clearing_faults": st.lists(st.sampled_from(["stale", "nan", "bogus"]), max_size=2),
        "on_log_error": st.sampled_from(["safe", "continue", "halt"]),
        "watchdog": st.booleans(),
        "experiment": st.text(max_size=10),
        "backend": st.sampled_from(["sim", "can", "replay", "x:Y"]),
        "options": st.dictionaries(
            st.sampled_from(["interface", "channel", "seed", "dbc", "log", "timeout_s"]),
            st.one_of(st.sampled_from(["virtual", "fuzz0"]), small, st.integers(0, 10)),
            max_size=3,
        ),
        "name": st.sampled_from(["a1", "a2", "bad name", ""]),
        "model": st.sampled_from([str(s.model), "model.json", "nosuch.json", str(s.folder)]),
        "calibration": st.sampled_from([str(s.model), "nosuch.json"]),
        "mode": st.sampled_from([*MODES, "bang-bang"]),
        "mpc": core,
        "ekf": core,
        "pid": core,
    }


def _table(model: type[Any], plausible: Mapping[str, st.SearchStrategy[Any]]) -> Any:
    keys = list(model.model_fields)
    return st.sets(st.sampled_from(keys), max_size=4).flatmap(
        lambda chosen: st.fixed_dictionaries(
            {k: plausible.get(k, st.floats(-1.0, 200.0)) for k in chosen}
        )
    )


def documents(s: Setup) -> st.SearchStrategy[dict[str, Any]]:
    """Config documents from the schema's keys (before mutation)."""
    p = _plausible(s)
    actuator = st.tuples(_table(ActuatorConfig, p), st.sampled_from(["a1", "a2"])).map(
        lambda t: {"name": t[1], "model": str(s.model), **t[0]}
    )
    return st.fixed_dictionaries(
        {
            "daemon": _table(DaemonConfig, p).map(
                lambda d: {"socket": str(s.folder / "s.sock"), "log_dir": "logs", **d}
            ),
            "actuator": st.lists(actuator, min_size=1, max_size=2),
        },
        optional={
            "daq": _table(DaqConfig, p),
            "sensor": st.lists(_table(SensorConfig, p).map(lambda d: {"name": "s1", **d})),
        },
    )


def _key(k: Any) -> str:
    return json.dumps(str(k))


def toml_value(v: Any) -> str:
    """`v` as a TOML value (inline tables and arrays for containers)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, datetime.date | datetime.time):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        pairs = (f"{_key(k)} = {toml_value(x)}" for k, x in v.items() if x is not None)
        return "{" + ", ".join(pairs) + "}"
    return json.dumps(str(v))


def toml_text(doc: Any) -> str:
    """A document as TOML: top-level scalars, `[table]`s and `[[array]]`s of tables (a key with
    no TOML form, None, is left out)."""
    limit = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        if not isinstance(doc, dict):
            return f"x = {toml_value(doc)}\n"
        head, body = [], []
        for k, v in doc.items():
            if isinstance(v, dict):
                body.append(f"[{_key(k)}]")
                body += [f"{_key(a)} = {toml_value(b)}" for a, b in v.items() if b is not None]
            elif isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
                for t in v:
                    body.append(f"[[{_key(k)}]]")
                    body += [f"{_key(a)} = {toml_value(b)}" for a, b in t.items() if b is not None]
            elif v is not None:
                head.append(f"{_key(k)} = {toml_value(v)}")
        return "\n".join([*head, *body]) + "\n"
    finally:
        sys.set_int_max_str_digits(limit)


def _variant(text: bytes, rng: random.Random) -> bytes:
    try:
        doc = tomllib.loads(text.decode())
    except (ValueError, RecursionError):
        return damage(text, rng)
    roll = rng.random()
    if roll < 0.2:
        return damage(text, rng) + f"\n# {CANARY}\n{CANARY} = ".encode()
    out = toml_text(mutate_doc(doc, rng, CONFIG_VALUES)).encode()
    return damage(out, rng) if roll < 0.4 else out


def _refused(err: ConfigError, text: bytes) -> None:
    expect(bool(err.problems), "ConfigError without problems")
    for p in err.problems:
        expect(isinstance(p, Problem), f"not a Problem: {p!r}")
        expect(isinstance(p.key, str) and isinstance(p.reason, str), f"bad problem {p!r}")
    message = str(err)
    try:
        tomllib.loads(text.decode())
    except (ValueError, RecursionError):  # not TOML: nothing of the file may come back
        canary_free(message, (CANARY,), "refusal of a non-TOML file")


def make_check(s: Setup) -> Any:
    """The check of one file's bytes (see the module doc)."""
    path = s.folder / "smactl.toml"

    def check(text: bytes) -> str:
        path.write_bytes(text)
        try:
            load_config(path)
        except ConfigError as err:
            _refused(err, text)
            return "refused by load_config"
        try:
            config_check(path)
        except ConfigError as err:
            _refused(err, text)
            return "refused by config check"
        return "valid"

    return check


def target() -> Target:
    """The `config` target."""
    return Target(
        name="config",
        doc=__doc__ or "",
        strategy=lambda s: batches(
            st.one_of(documents(s).map(lambda d: toml_text(d).encode()), st.binary(max_size=300)),
            _variant,
        ),
        make_check=make_check,
        setup=setup,
        slow_s=5.0,
    )
