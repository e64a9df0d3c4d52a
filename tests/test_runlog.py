"""RunData: real MCAP files written with mcap's Writer (zstd chunks, json messages, jsonschema
schemas, nan as null, as smactl.mcaplog writes them), read back whole, cut and damaged."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from smactl.runlog import MCAP_MAGIC, RunData, RunLogError

Messages = list[tuple[str, dict[str, Any]]]


def _null(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _null(v) for k, v in obj.items()}
    return obj


def write_mcap(
    path: Path,
    messages: Sequence[tuple[str, Mapping[str, Any]]],
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    attachments: Mapping[str, bytes] | None = None,
    chunk_size: int = 4096,
    summary: bool = True,
) -> Path:
    """A log as the smactl logger writes it; `summary=False` leaves the summary out."""
    extra: dict[str, Any] = {}
    if not summary:
        extra = dict(
            index_types=IndexType.NONE,
            use_statistics=False,
            use_summary_offsets=False,
            repeat_channels=False,
            repeat_schemas=False,
        )
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD, **extra)
        w.start(profile="", library="test")
        for name, md in (metadata or {}).items():
            w.add_metadata(name, dict(md))
        for name, data in (attachments or {}).items():
            w.add_attachment(0, 0, name, "application/json", data)
        schema = json.dumps({"type": "object"}).encode()
        sid = w.register_schema("smactl.Test", "jsonschema", schema)
        channels: dict[str, int] = {}
        for topic, msg in messages:
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "json", sid)
            ns = round(max(0.0, float(msg.get("t") or 0.0)) * 1e9)
            data = json.dumps(_null(dict(msg)), allow_nan=False).encode()
            w.add_message(channels[topic], ns, data, ns)
        w.finish()
    return path


def synthetic_messages(n: int = 400, actuators: Sequence[str] = ("a1",)) -> Messages:
    """n periods of state + control per actuator, a loop message, a few events/commands."""
    out: Messages = []
    for k in range(n):
        t = 0.03 * k
        for i, name in enumerate(actuators):
            out.append(
                (
                    f"/sma/{name}/state",
                    {
                        "t": t,
                        "current_a": 0.2 + 1e-4 * k,
                        "voltage_v": math.nan if k % 7 == 0 else 1.0,
                        "resistance_ohm": 5.0,
                        "strain": 0.01 + 1e-6 * k + i,
                        "temperature_c": 40.0 + 0.01 * k,
                        "strain_pred": 0.01,
                        "strain_pred_offline": 0.011,
                        "setpoint": 0.01,
                        "mode": "mpc" if k < n // 2 else "pid",
                        "fault": "none",
                        "strain_true": 0.01 + 1e-6 * k,
                        "temperature_true_c": 41.0,
                    },
                )
            )
            out.append(
                (
                    f"/sma/{name}/control",
                    {
                        "t": t,
                        "command_a": 0.2 + 1e-4 * k,
                        "mpc_cost": 1e-6,
                        "mpc_iterations": 3,
                        "solve_us": 12.5,
                        "ekf_innovation": 1e-5,
                        "ekf_p_trace": 1e-4,
                        "ekf_status": 0,
                        "bias": 0.0,
                    },
                )
            )
        out.append(
            (
                "/loop",
                {
                    "t": t,
                    "period_us": 30000.0,
                    "lateness_us": 10.0 * (k % 5),
                    "overrun": k % 50 == 49,
                    "step_us": 80.0,
                },
            )
        )
        if k % 100 == 0:
            out.append(
                (
                    "/events",
                    {
                        "t": t,
                        "level": "info",
                        "code": "segment",
                        "message": f"part {k // 100}",
                        "actuator": None,
                    },
                )
            )
            out.append(
                (
                    "/commands",
                    {"t": t, "request": '{"cmd":"set"}', "accepted": True, "reason": None},
                )
            )
    return out


META = {"run": {"smactl_version": "0.1.0", "backend": "sim", "experiment": "steps"}}
ATTACH = {"smactl.toml": b"[loop]\nperiod_s = 0.03\n", "model.json": b'{"format":"smactl-model"}'}


@pytest.fixture(scope="module")
def log_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "steps--anpmpc.mcap"
    return write_mcap(path, synthetic_messages(), META, ATTACH)


@pytest.fixture(scope="module")
def full_run(log_file: Path) -> RunData:
    return RunData.from_mcap(log_file)


def test_complete_log_reads_back_every_signal(log_file: Path) -> None:
    run = RunData.from_mcap(log_file)
    assert run.recovered.complete
    assert run.recovered.messages == len(synthetic_messages())
    assert "index" in run.recovered.message
    a = run.actuator("a1")
    assert len(a) == 400
    np.testing.assert_allclose(a.t, 0.03 * np.arange(400))
    np.testing.assert_allclose(a.state["strain"], 0.01 + 1e-6 * np.arange(400))
    np.testing.assert_allclose(a.control["command_a"], 0.2 + 1e-4 * np.arange(400))
    assert np.isnan(a.state["voltage_v"][0]) and a.state["voltage_v"][1] == 1.0  # null -> nan
    assert a.state["mode"][0] == "mpc" and a.state["mode"][-1] == "pid"
    assert a.reference_key() == "strain_true"
    assert run.loop["overrun"].dtype == bool and int(run.loop["overrun"].sum()) == 8
    assert len(run.events) == 4 and run.events[1]["message"] == "part 1"
    assert run.events[0]["actuator"] is None
    assert len(run.commands) == 4 and run.commands[0]["accepted"] is True
    assert run.experiment == "steps" and run.run_info["backend"] == "sim"
    assert run.attachment_names == ["smactl.toml", "model.json"]
    assert run.attachments["smactl.toml"] == ATTACH["smactl.toml"]
    assert run.source == str(log_file)


def test_log_without_summary_is_complete_by_linear_scan(tmp_path: Path) -> None:
    msgs = synthetic_messages(120)
    path = write_mcap(tmp_path / "nosummary.mcap", msgs, META, ATTACH, summary=False)
    run = RunData.from_mcap(path)
    assert run.recovered.complete and run.recovered.messages == len(msgs)
    assert "linearly" in run.recovered.message
    assert len(run.actuator()) == 120 and run.attachment_names == list(ATTACH)


def _prefix_checks(run: RunData, full: RunData) -> int:
    """Asserts the recovered run is a prefix of the full one; returns its period count."""
    n = len(run.actuators["a1"]) if "a1" in run.actuators else 0
    if n:
        a, b = run.actuators["a1"], full.actuators["a1"]
        np.testing.assert_array_equal(a.t, b.t[:n])
        np.testing.assert_array_equal(a.state["strain"], b.state["strain"][:n])
        # the control of the last period may be the part that was cut off
        ok = np.isfinite(a.control["command_a"])
        np.testing.assert_array_equal(a.control["command_a"][ok], b.control["command_a"][:n][ok])
        assert np.all(ok[:-1])
    return n


@pytest.mark.parametrize("fraction", [0.05, 0.25, 0.5, 0.75, 0.97])
def test_cut_log_recovers_a_prefix_and_says_so(
    log_file: Path, full_run: RunData, tmp_path: Path, fraction: float
) -> None:
    data = log_file.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    run = RunData.from_mcap(cut)
    info = run.recovered
    assert not info.complete
    assert "incomplete" in info.message and str(cut) in info.message
    assert f"recovered {info.messages} messages" in info.message
    assert info.messages <= full_run.recovered.messages
    assert info.bytes_total == cut.stat().st_size
    n = _prefix_checks(run, full_run)
    if fraction >= 0.25:
        assert n > 0 and run.metadata == full_run.metadata
        assert run.attachments == full_run.attachments
    if fraction >= 0.5:
        # chunks are ~4 KiB: everything but the last few chunks survives
        assert n >= 0.8 * fraction * 400, n


def test_recovered_amount_grows_with_the_cut_offset(log_file: Path, tmp_path: Path) -> None:
    data = log_file.read_bytes()
    counts = []
    for frac in (0.2, 0.4, 0.6, 0.8):
        p = tmp_path / f"cut{frac}.mcap"
        p.write_bytes(data[: int(len(data) * frac)])
        counts.append(RunData.from_mcap(p).recovered.messages)
    assert counts == sorted(counts) and counts[0] < counts[-1]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(cut=st.integers(min_value=len(MCAP_MAGIC), max_value=10**9))
def test_any_cut_never_raises_and_is_a_prefix(
    log_file: Path, full_run: RunData, tmp_path: Path, cut: int
) -> None:
    data = log_file.read_bytes()
    cut = cut % (len(data) - len(MCAP_MAGIC)) + len(MCAP_MAGIC)  # strictly shorter than the file
    p = tmp_path / "any.mcap"
    p.write_bytes(data[:cut])
    run = RunData.from_mcap(p)
    assert not run.recovered.complete
    _prefix_checks(run, full_run)


def _subset_checks(run: RunData, full: RunData) -> int:
    """Every recovered period equals the full run's period at the same t."""
    if "a1" not in run.actuators:
        return 0
    a, b = run.actuators["a1"], full.actuators["a1"]
    rows = np.searchsorted(b.t, a.t)
    np.testing.assert_array_equal(b.t[rows], a.t)
    got = np.isfinite(a.state["strain"])  # a period whose state was lost has only control
    np.testing.assert_array_equal(a.state["strain"][got], b.state["strain"][rows][got])
    return int(np.sum(got))


def _chunk_spans(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def _damage(data: bytes, at: int, how: str, n: int = 48) -> bytes:
    out = bytearray(data)
    out[at : at + n] = bytes(n) if how == "zero" else bytes(b ^ 0xFF for b in out[at : at + n])
    return bytes(out)


@pytest.mark.parametrize("where", [0.3, 0.5, 0.8])
@pytest.mark.parametrize("how", ["zero", "flip"])
def test_damaged_chunk_is_reported_and_the_rest_kept(
    log_file: Path, full_run: RunData, tmp_path: Path, where: float, how: str
) -> None:
    spans = _chunk_spans(log_file)
    start, length = spans[int(len(spans) * where)]
    p = tmp_path / "damaged.mcap"
    p.write_bytes(_damage(log_file.read_bytes(), start + length // 2, how))
    run = RunData.from_mcap(p)
    assert not run.recovered.complete, run.recovered.message
    assert "damaged" in run.recovered.message
    assert run.recovered.messages < full_run.recovered.messages
    n = _subset_checks(run, full_run)
    assert 0.8 * where * 400 < n < 400


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    at=st.integers(min_value=len(MCAP_MAGIC), max_value=10**9),
    how=st.sampled_from(["zero", "flip"]),
)
def test_damage_anywhere_never_raises_and_never_invents(
    log_file: Path, full_run: RunData, tmp_path: Path, at: int, how: str
) -> None:
    data = log_file.read_bytes()
    at = at % (len(data) - 2 * len(MCAP_MAGIC)) + len(MCAP_MAGIC)
    p = tmp_path / "hit.mcap"
    p.write_bytes(_damage(data, at, how, 16))
    run = RunData.from_mcap(p)
    if run.recovered.complete:  # the damage hit an index or padding: nothing lost
        assert run.recovered.messages == full_run.recovered.messages
    _subset_checks(run, full_run)


@pytest.mark.parametrize(
    "content", [b"", b"hello, world\n" * 10, b"\x89MCA", json.dumps({"t": 0}).encode()]
)
def test_not_mcap_is_a_clear_error_naming_the_file(tmp_path: Path, content: bytes) -> None:
    p = tmp_path / "notes.txt"
    p.write_bytes(content)
    with pytest.raises(RunLogError, match=r"notes\.txt: not an MCAP file"):
        RunData.from_mcap(p)


def test_missing_file_raises_oserror(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        RunData.from_mcap(tmp_path / "nope.mcap")


def test_progress_goes_to_stderr_only_when_asked(
    log_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    RunData.from_mcap(log_file)
    quiet = capsys.readouterr()
    assert quiet.out == "" and quiet.err == ""
    RunData.from_mcap(log_file, progress=True)
    loud = capsys.readouterr()
    assert loud.out == "" and log_file.name in loud.err
    data = log_file.read_bytes()
    cut = tmp_path / "cutp.mcap"
    cut.write_bytes(data[: len(data) // 2])
    RunData.from_mcap(cut, progress=True)
    assert "cutp.mcap" in capsys.readouterr().err


# -- from_messages (no file) ----------------------------------------------------------------


def test_from_messages_aligns_state_and_control_on_t() -> None:
    msgs: Messages = [
        ("/sma/x/state", {"t": 0.0, "strain": 0.1}),
        ("/sma/x/control", {"t": 0.0, "command_a": 0.2}),
        ("/sma/x/control", {"t": 0.03, "command_a": 0.3}),  # its state was lost
        ("/sma/x/state", {"t": 0.06, "strain": 0.3}),  # its control was lost
        ("/sma/x/state", {"t": 0.09, "strain": 0.4}),
        ("/sma/x/control", {"t": 0.09, "command_a": 0.5}),
    ]
    a = RunData.from_messages(msgs).actuator("x")
    np.testing.assert_allclose(a.t, [0.0, 0.03, 0.06, 0.09])
    np.testing.assert_allclose(a.control["t"], a.t)
    np.testing.assert_allclose(a.state["strain"], [0.1, np.nan, 0.3, 0.4])
    np.testing.assert_allclose(a.control["command_a"], [0.2, 0.3, np.nan, 0.5])
    assert list(a.state["mode"]) == ["", "", "", ""]


def test_from_messages_keeps_repeated_times_apart() -> None:
    msgs: Messages = [("/sma/x/state", {"t": 1.0, "strain": s}) for s in (0.1, 0.2)]
    msgs += [("/sma/x/control", {"t": 1.0, "command_a": 0.3})]
    a = RunData.from_messages(msgs).actuator()
    np.testing.assert_allclose(a.state["strain"], [0.1, 0.2])
    np.testing.assert_allclose(a.control["command_a"], [0.3, np.nan])


def test_from_messages_fills_documented_keys_and_keeps_other_topics() -> None:
    msgs: Messages = [
        ("/sma/w/state", {"t": 0.0, "strain": 0.02, "mode": "identify-fod-0", "extra": 4}),
        ("/sma/w/identify", {"t": 0.0, "curve": "fod", "index": 0, "level_a": 0.15}),
    ]
    run = RunData.from_messages(msgs)
    a = run.actuator()
    assert np.isnan(a.state["strain_pred_offline"][0]) and a.state["fault"][0] == ""
    assert np.isnan(a.control["command_a"][0]) and a.state["extra"][0] == 4.0
    assert a.reference_key() == "strain"
    assert run.other["/sma/w/identify"][0]["curve"] == "fod"
    assert run.loop["lateness_us"].shape == (0,) and run.events == []
    assert run.recovered.complete and run.recovered.messages == 2


def test_actuator_lookup_errors_name_the_choices() -> None:
    run = RunData.from_messages(synthetic_messages(3, actuators=("a1", "a2")))
    with pytest.raises(ValueError, match=r"name one actuator of \['a1', 'a2'\]"):
        run.actuator()
    with pytest.raises(ValueError, match="no actuator 'zz'"):
        run.actuator("zz")
    assert run.actuator("a2").state["strain"][0] == pytest.approx(1.01)


def test_window_selects_periods() -> None:
    a = RunData.from_messages(synthetic_messages(100)).actuator()
    w = a.window(0.3, 0.6)
    np.testing.assert_allclose(w.t, a.t[10:20])
    assert len(w.control["command_a"]) == 10


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["state", "control"]), st.integers(0, 30)),
        max_size=60,
    )
)
# Found by a non-CI run: the same times on both topics, out of order, skipped the sort.
@example([("state", 1), ("state", 0), ("control", 1), ("control", 0)])
def test_alignment_loses_no_sample(items: list[tuple[str, int]]) -> None:
    msgs: Messages = [
        (f"/sma/p/{kind}", {"t": 0.5 * k, "strain" if kind == "state" else "command_a": k + 0.25})
        for kind, k in items
    ]
    run = RunData.from_messages(msgs)
    if not items:
        assert run.actuators == {}
        return
    a = run.actuator()
    assert np.all(np.diff(a.t) >= 0)
    for kind, key in (("state", "strain"), ("control", "command_a")):
        got = a.get(key)
        want = sorted(k + 0.25 for kd, k in items if kd == kind)
        assert sorted(got[np.isfinite(got)].tolist()) == want
        # each logged value sits at its own t
        assert np.allclose(got[np.isfinite(got)], 2 * a.t[np.isfinite(got)] + 0.25)

    def count(kind: str, j: int) -> int:
        return sum(1 for kd, k in items if kd == kind and k == j)

    assert len(a) == sum(max(count("state", j), count("control", j)) for j in range(31))


def test_file_and_messages_agree(log_file: Path) -> None:
    a = RunData.from_mcap(log_file).actuator()
    b = RunData.from_messages(synthetic_messages()).actuator()
    for k in a.state:
        np.testing.assert_array_equal(a.state[k], b.state[k])
    for k in a.control:
        np.testing.assert_array_equal(a.control[k], b.control[k])


def test_cut_in_the_summary_keeps_every_message_but_is_not_complete(tmp_path: Path) -> None:
    """A long log (3000 periods, hundreds of chunks) cut in its summary section: every message
    survives, and the log still says it is incomplete (no footer)."""
    path = write_mcap(tmp_path / "long.mcap", synthetic_messages(3000), META, ATTACH)
    whole = RunData.from_mcap(path)
    assert len(whole.actuator()) == 3000 and whole.recovered.complete
    cut = tmp_path / "long-cut.mcap"
    cut.write_bytes(path.read_bytes()[:-10])
    part = RunData.from_mcap(cut)
    assert not part.recovered.complete and "incomplete" in part.recovered.message
    assert part.recovered.messages == whole.recovered.messages
    np.testing.assert_array_equal(part.actuator().t, whole.actuator().t)


_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.none(),
    st.booleans(),
    st.text(max_size=3),
    st.sampled_from(["1", "-2.5", "nan", "inf"]),  # text NumPy would read as a number
    st.lists(st.floats(allow_nan=False), max_size=2),
    st.dictionaries(st.text(max_size=1), st.integers(), max_size=1),
)


@given(first=st.floats(allow_nan=True), rest=st.lists(_VALUES, max_size=12))
def test_a_number_column_converts_as_each_value_would(first, rest):
    # NumPy converts the column in one call; the per-value rule (text, nested values -> nan)
    # must come out the same, whatever the column mixes.
    from smactl import runlog

    values = [first, *rest]
    got = runlog._column("x", values)
    want = np.array([runlog._to_float(v) for v in values])
    assert got.dtype == np.float64 and got.shape == (len(values),)
    np.testing.assert_array_equal(got, want)
