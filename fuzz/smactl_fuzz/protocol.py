"""Target `protocol`: one request line through the control socket's decoder and validator
(`smactl.loop.control.protocol.decode_request`, `RequestValidator.command`) and the reply and
`/commands` record the server makes of it.

What must hold for any line: the only error is a `RefusalError` with a reason; an accepted
command is inside the config's ranges (finite, a known actuator and mode, a trajectory whose
every value lies in the range); the reply is one line of JSON; the `/commands` record is valid
against its schema; no refusal quotes a file the daemon read for the client (the canaries of
the files below).

Inputs: arbitrary bytes; valid requests of every command (`requests()`), mutated at the JSON
level (`mutate.mutated`) and then at the byte level (`mutate.damaged`).
"""

from __future__ import annotations

import json
import math
import os
import random
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import jsonschema
from hypothesis import strategies as st

from smactl.config import Config, validate_config
from smactl.config.modes import MODES
from smactl.loop.control import RequestRecord, RequestValidator
from smactl.loop.control.commands import ModeCommand, PidCommand, SetCommand, TrajCommand
from smactl.loop.control.protocol import RefusalError, decode_request, reply, request_text
from smactl.mcaplog import decode_message, encode_message
from smactl.mcaplog.schemas import COMMAND
from smactl_fuzz.harness import Target, canary_free, expect
from smactl_fuzz.mutate import batches, damage, dumps, mutate_doc

#: What a file the daemon reads for a client holds, which no refusal may repeat.
CANARY_TEXT = "hunter2canary"
CANARY_NUMBER = "7.31337"
CANARIES = (CANARY_TEXT, CANARY_NUMBER, "31337")
ACTUATORS = {
    "left": {"strain_min": 0.0, "strain_max": 0.05, "u_min_a": 0.15, "u_max_a": 0.5},
    "right": {"strain_min": -0.01, "strain_max": 0.03, "u_min_a": 0.1, "u_max_a": 0.4},
}


@dataclass(frozen=True)
class Setup:
    """The config the validator checks against and the files `traj file` requests name."""

    config: Config
    files: tuple[str, ...]


def _write_files(d: Path) -> tuple[str, ...]:
    """Files a `traj file` request may name: good, out of range with a canary, text with a
    canary, binary, a directory, a FIFO, a device, one that is not there."""
    (d / "ok.csv").write_text("t,strain\n0,0.01\n1,0.02\n2,0.015\n")
    (d / "secret.csv").write_text(f"0,0.01\n1,{CANARY_NUMBER}\n")
    (d / "secret.txt").write_text(f"password = {CANARY_TEXT}\n")
    (d / "mixed.csv").write_text(f"0,0.01\n1,{CANARY_TEXT}\n")
    (d / "bin").write_bytes(bytes(range(256)) + CANARY_TEXT.encode())
    (d / "dir").mkdir()
    os.mkfifo(d / "fifo")
    secret = d / "private.csv"
    secret.write_text(f"0,{CANARY_NUMBER}\n")
    secret.chmod(0o600)
    names = ["ok.csv", "secret.csv", "secret.txt", "mixed.csv", "bin", "dir", "fifo"]
    names += ["private.csv", "missing.csv"]
    return (*(str(d / n) for n in names), "/dev/zero", "/dev/null", "/proc/self/environ")


@contextmanager
def setup() -> Iterator[Setup]:
    """A two-actuator config and the files, in a temporary folder."""
    with TemporaryDirectory(prefix="smactl-fuzz-") as tmp:
        d = Path(tmp)
        acts = [{"name": name, **limits} for name, limits in ACTUATORS.items()]
        config = validate_config({"daemon": {"log_dir": str(d)}, "actuator": acts}, base_dir=d)
        yield Setup(config, _write_files(d))


def _number(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Mostly inside [lo, hi], sometimes just outside."""
    return st.one_of(st.floats(lo, hi), st.floats(lo - 0.05, hi + 0.05, allow_nan=False))


def _trajectory(files: tuple[str, ...]) -> st.SearchStrategy[dict[str, Any]]:
    level = _number(-0.01, 0.05)
    return st.one_of(
        st.fixed_dictionaries(
            {"kind": st.just("step"), "levels": st.lists(level, min_size=1, max_size=5)},
            optional={"dwell_s": st.floats(1e-4, 100), "repeat": st.booleans()},
        ),
        st.fixed_dictionaries(
            {
                "kind": st.just("sine"),
                "offset": level,
                "amplitude": st.floats(-0.03, 0.03),
                "freq_hz": st.floats(0.001, 2000),
            },
            optional={"phase_rad": st.floats(-10, 10), "duration_s": st.floats(0.1, 100)},
        ),
        st.fixed_dictionaries(
            {"kind": st.just("ramp"), "start": level, "end": level},
            optional={"duration_s": st.floats(0.1, 100), "rate": st.floats(1e-4, 1)},
        ),
        st.fixed_dictionaries(
            {
                "kind": st.just("file"),
                "samples": st.lists(st.tuples(st.floats(0, 100), level), min_size=1, max_size=5),
            }
        ),
        st.fixed_dictionaries({"kind": st.just("file"), "path": st.sampled_from(files)}),
    )


def requests(files: tuple[str, ...]) -> st.SearchStrategy[dict[str, Any]]:
    """Valid (or nearly valid) requests of every command."""
    actuator = st.sampled_from([*ACTUATORS, "nosuch"])
    common = {"id": st.one_of(st.integers(-5, 2**40), st.text(max_size=70)), "actuator": actuator}

    def req(cmd: str, required: dict[str, Any], optional: dict[str, Any]) -> Any:
        return st.fixed_dictionaries(
            {"cmd": st.just(cmd), **required}, optional={**common, **optional}
        )

    traj = st.tuples(
        req("traj", {}, {"quantity": st.sampled_from(["strain", "current"])}), _trajectory(files)
    ).map(lambda p: {**p[0], **p[1]})
    return st.one_of(
        req("set", {"strain": _number(-0.01, 0.05)}, {}),
        req("set", {"current_a": _number(0.1, 0.5)}, {}),
        req("set", {}, {"strain": _number(-0.01, 0.05), "current_a": _number(0.1, 0.5)}),
        traj,
        req("mode", {"mode": st.sampled_from([*MODES, "bogus"])}, {}),
        req(
            "pid",
            {},
            {
                "kp": _number(-100, 0),
                "ti": _number(0, 10),
                "td": _number(0, 1),
                "n_filter": _number(0, 20),
                "tt": _number(0, 10),
            },
        ),
        req("stop", {}, {"exit": st.booleans()}),
        req("clear", {}, {"reason": st.text(max_size=300)}),
        st.fixed_dictionaries({"cmd": st.sampled_from(["status", "reload"])}),
    )


def variant(line: bytes, rng: random.Random) -> bytes:
    """A mutant of a request line: as JSON if it is JSON (then damaged one time in three),
    else byte by byte."""
    try:
        doc = json.loads(line)
    except (ValueError, RecursionError):
        return damage(line, rng)
    out = dumps(mutate_doc(doc, rng)).encode()
    return damage(out, rng) if rng.random() < 0.3 else out


def lines(files: tuple[str, ...]) -> st.SearchStrategy[list[bytes]]:
    """Batches of request lines: raw bytes, or valid requests, and their mutants."""
    base = st.one_of(
        st.binary(max_size=200),
        st.text(max_size=200).map(str.encode),
        requests(files).map(lambda d: dumps(d).encode()),
    )
    return batches(base, variant)


def _in(x: Any, lo: float, hi: float) -> bool:
    return isinstance(x, float) and math.isfinite(x) and lo <= x <= hi


def _accepted(cmd: Any) -> None:
    """An accepted command is inside the config's ranges: what reaches the loop is safe."""
    if isinstance(cmd, SetCommand):
        limits = ACTUATORS[cmd.actuator]
        expect((cmd.strain is None) != (cmd.current_a is None), f"set with both: {cmd}")
        if cmd.strain is not None:
            ok = _in(cmd.strain, limits["strain_min"], limits["strain_max"])
        else:
            ok = _in(cmd.current_a, limits["u_min_a"], limits["u_max_a"])
        expect(ok, f"set out of range accepted: {cmd}")
    elif isinstance(cmd, TrajCommand):
        limits = ACTUATORS[cmd.actuator]
        key = "strain" if cmd.quantity == "strain" else "u"
        lo, hi = (
            (limits["strain_min"], limits["strain_max"])
            if key == "strain"
            else (limits["u_min_a"], limits["u_max_a"])
        )
        for tau in (-1.0, 0.0, 0.37, 1.0, 12.5, 1e3, 1e12, math.inf, math.nan):
            v = float(cmd.trajectory.value(tau))
            expect(_in(v, lo, hi), f"traj value {v!r} at tau {tau} outside [{lo}, {hi}]: {cmd}")
    elif isinstance(cmd, ModeCommand):
        expect(cmd.mode in MODES, f"unknown mode accepted: {cmd}")
    elif isinstance(cmd, PidCommand):
        g = cmd.gains
        expect(bool(g) and all(math.isfinite(v) for v in g.values()), f"pid gains: {cmd}")
        positive = all(g.get(k, 1.0) > 0 for k in ("ti", "n_filter", "tt"))
        expect(positive and g.get("td", 0.0) >= 0, f"pid gain out of range accepted: {cmd}")


_COMMANDS = jsonschema.Draft202012Validator(COMMAND)


def _record(record: RequestRecord) -> None:
    """The `/commands` message is valid and the log's encoder writes it (a None left out)."""
    msg = {k: v for k, v in record.to_log(1.0).items() if v is not None}
    _COMMANDS.validate(msg)
    decode_message(encode_message(msg))


def make_check(s: Setup) -> Any:
    """The check of one line (see the module doc)."""
    validator = RequestValidator(s.config)

    def check(line: bytes) -> str:
        record = RequestRecord(request_text(line), False, None)
        rid = None
        try:
            obj, rid, cmd = decode_request(line)
            command = validator.command(obj, uid=1000)
        except RefusalError as refused:
            expect(isinstance(refused.reason, str) and bool(refused.reason), "empty reason")
            canary_free(refused.reason, CANARIES, "refusal")
            out = reply(rid, False, reason=refused.reason)
            _record(RequestRecord(record.request, False, refused.reason, rid))
            outcome = "refused"
        else:
            _accepted(command)
            out = reply(rid, True, result={"queued": cmd})
            _record(RequestRecord(record.request, True, None, rid, cmd))
            outcome = f"accepted {cmd}"
        expect(out.endswith(b"\n") and out.count(b"\n") == 1, f"reply not one line: {out!r}")
        expect(isinstance(json.loads(out)["ok"], bool), "reply without ok")
        return outcome

    return check


def target() -> Target:
    """The `protocol` target."""
    return Target(
        name="protocol",
        doc=__doc__ or "",
        strategy=lambda s: lines(s.files),
        make_check=make_check,
        setup=setup,
    )
