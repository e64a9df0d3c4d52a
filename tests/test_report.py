"""report: the figures of merit of synthetic runs whose values are known in closed form, the
report's table carrying exactly those numbers, and the whole chain from MCAP files on disk."""

from __future__ import annotations

import base64
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smactl.experiments import report
from smactl.experiments.html import write_html
from smactl.experiments.report import (
    ExperimentRun,
    IdentificationSection,
    PredictionSection,
    ReportSections,
    Window,
    fmt,
    metrics_for_run,
)
from smactl.runlog import RunData
from test_plots import png_size
from test_runlog import write_mcap

from reference import mlp_value

TS = 0.03
Messages = list[tuple[str, dict[str, Any]]]


def _periods(name: str, rows: Sequence[dict[str, Any]]) -> Messages:
    """State + control messages of one actuator from per-period dicts (control keys split)."""
    ctrl_keys = {"command_a", "mpc_cost", "mpc_iterations", "solve_us", "ekf_innovation"}
    out: Messages = []
    for r in rows:
        out.append((f"/sma/{name}/state", {k: v for k, v in r.items() if k not in ctrl_keys}))
        ctrl = {k: v for k, v in r.items() if k in ctrl_keys}
        out.append((f"/sma/{name}/control", {"t": r["t"], **ctrl}))
    return out


# -- steps: first-order responses, figures in closed form -----------------------------------

LEVELS = [(0.01, 200), (0.03, 400), (0.02, 400)]  # (setpoint, periods)


def steps_run(tau: float, current_a: float, resistance: float, offset: float = 0.0) -> Messages:
    """Each step approached as r1 + (r0 - r1) exp(-j Ts / tau); constant current."""
    rows, r0, k = [], LEVELS[0][0], 0
    for r1, n in LEVELS:
        for j in range(n):
            y = r1 + (r0 - r1) * math.exp(-j * TS / tau) + offset
            rows.append(
                {
                    "t": k * TS,
                    "setpoint": r1,
                    "strain_true": y,
                    "strain": y + 1e-3,
                    "resistance_ohm": resistance,
                    "command_a": current_a,
                    "current_a": current_a,
                    "temperature_c": 50.0 + 10 * y,
                    "strain_pred": y + 2e-4,
                    "strain_pred_offline": y - 3e-3,
                    "mode": "mpc",
                }
            )
            k += 1
        r0 = r1
    return _periods("wire", rows)


def steps_expected(tau: float, current_a: float, resistance: float) -> dict[str, float]:
    q = math.exp(-TS / tau)
    j_set = math.ceil(tau * math.log(20.0) / TS)  # first sample inside the 5 % band
    sizes = [abs(LEVELS[i][0] - LEVELS[i - 1][0]) for i in (1, 2)]
    lengths = [LEVELS[i][1] for i in (1, 2)]

    def geo(a: int, b: int) -> float:  # sum_{j=a}^{b-1} q^(2j)
        return q ** (2 * a) * (1 - q ** (2 * (b - a))) / (1 - q**2)

    total = sum(s * s * geo(0, n) for s, n in zip(sizes, lengths, strict=True))
    tail = sum(s * s * geo(j_set, n) for s, n in zip(sizes, lengths, strict=True))
    n_all = sum(n for _, n in LEVELS)
    duration = (n_all - 1) * TS
    return {
        "rms": math.sqrt(total / n_all),
        "max_error": max(sizes),
        "settling_time_s_mean": j_set * TS,
        "settling_time_s_max": j_set * TS,
        "settled_rms": math.sqrt(tail / sum(n - j_set for n in lengths)),
        "unsettled_steps": 0.0,
        "steps": 2.0,
        "current_rms_a": current_a,
        "slew_a_per_s": 0.0,
        "energy_j": current_a**2 * resistance * duration,
        "anpm_rms": 2e-4,
        "npm_rms": 3e-3,
        "samples": float(n_all),
        "duration_s": duration,
    }


def _run(msgs: Messages, experiment: str, source: str = "<synthetic>") -> RunData:
    return RunData.from_messages(msgs, {"run": {"experiment": experiment}}, source=source)


@pytest.mark.parametrize(("tau", "amps", "ohms"), [(0.5, 0.3, 4.0), (1.0, 0.25, 5.0)])
def test_step_figures_match_closed_form(tau: float, amps: float, ohms: float) -> None:
    m = metrics_for_run(_run(steps_run(tau, amps, ohms), "steps"), "wire", "steps")
    want = steps_expected(tau, amps, ohms)
    for k, v in want.items():
        assert m[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_reference_is_strain_true_when_logged_else_strain() -> None:
    msgs = steps_run(0.5, 0.3, 4.0, offset=0.0)
    with_true = metrics_for_run(_run(msgs, "steps"), kind="steps")
    stripped = [(t, {k: v for k, v in m.items() if k != "strain_true"}) for t, m in msgs]
    measured = metrics_for_run(_run(stripped, "steps"), kind="steps")
    assert with_true["max_error"] == pytest.approx(0.02)
    # the measured strain is the true one + 1e-3: the first step's error, -0.02 at its start,
    # becomes -0.019
    assert measured["max_error"] == pytest.approx(0.019)


# -- sines: errors A sin(2 pi k / M) over whole periods --------------------------------------


def sine_run(amp: float, n: int = 2000, m: int = 100, current_a: float = 0.3) -> Messages:
    rows = []
    for k in range(n):
        t = k * TS
        sp = 0.02 + 0.01 * math.sin(2 * math.pi * 0.05 * t)
        e = amp * math.sin(2 * math.pi * k / m)
        u = current_a + (0.01 if k % 2 else 0.0)  # slew: 0.01 A per period
        rows.append(
            {
                "t": t,
                "setpoint": sp,
                "strain_true": sp + e,
                "strain": sp + e,
                "command_a": u,
                "temperature_c": 60.0,
                "strain_pred": sp + e,
                "strain_pred_offline": sp + e,
                "resistance_ohm": None,
            }
        )
    return _periods("wire", rows)


@given(amp=st.floats(1e-5, 5e-3), periods=st.integers(1, 8), m=st.integers(3, 200))
@settings(max_examples=60, deadline=None)
def test_sine_rms_is_amplitude_over_root_two(amp: float, periods: int, m: int) -> None:
    run = _run(sine_run(amp, n=periods * m, m=m), "sine-0.05hz")
    got = metrics_for_run(run, kind="tracking")
    assert got["rms"] == pytest.approx(amp / math.sqrt(2), rel=1e-9)
    assert got["max_error"] <= amp * (1 + 1e-12)
    assert got["max_error"] >= amp * math.cos(math.pi / m) * (1 - 1e-12)  # sampled peak
    assert math.isnan(got["energy_j"])  # no resistance logged: no energy, not a guess
    assert "settled_rms" not in got


def test_sine_slew_and_current_in_closed_form() -> None:
    got = metrics_for_run(_run(sine_run(1e-3, n=1000), "sine-0.1hz"), kind="tracking")
    # |du| = 0.01 A every period, over 999 periods of 30 ms
    assert got["slew_a_per_s"] == pytest.approx(0.01 * 999 / (999 * TS))
    assert got["current_rms_a"] == pytest.approx(math.sqrt((0.3**2 + 0.31**2) / 2))


# -- open loop: per-window constant NPM offsets, +-1e-4 ANPM ---------------------------------

RATES = [("5 mA/s", 0.008), ("10 mA/s", 0.009), ("20 mA/s", 0.0085)]


def prediction_run(n_each: int = 300, noise: float = 0.0, true: bool = True) -> Messages:
    """Three windows of a slow strain; the measured strain is off by +-`noise` in a pattern
    orthogonal to the ANPM's +-1e-4 over every 4 periods; `true`: log `strain_true`."""
    rows, msgs, k = [], [], 0
    for label, off in RATES:
        msgs.append(
            (
                "/events",
                {
                    "t": k * TS,
                    "level": "info",
                    "code": "segment",
                    "message": label,
                    "actuator": "wire",
                },
            )
        )
        for _ in range(n_each):
            y = 0.02 + 0.015 * math.sin(0.01 * k)
            rows.append(
                {
                    "t": k * TS,
                    "strain_true": y if true else None,
                    "strain": y + noise * (-1) ** (k // 2),
                    "setpoint": None,
                    "strain_pred_offline": y + off,
                    "strain_pred": y + 1e-4 * (-1) ** k,
                    "temperature_c": 40.0 + 30 * math.sin(0.01 * k),
                    "command_a": 0.3,
                    "current_a": 0.3,
                    "mode": "open-loop",
                }
            )
            k += 1
    return msgs + _periods("wire", rows)


def test_prediction_windows_from_events_and_their_figures() -> None:
    run = _run(prediction_run(), "open-loop-random")
    ws = report.windows_from_events(run)
    assert [w.label for w in ws] == [r for r, _ in RATES]
    assert ws[0].t_start == 0.0 and ws[0].t_end == pytest.approx(300 * TS)
    assert math.isinf(ws[-1].t_end)
    for w, (_, off) in zip(ws, RATES, strict=True):
        m = metrics_for_run(run, kind="prediction", window=(w.t_start, w.t_end))
        assert m["samples"] == 300
        assert m["npm_rms"] == pytest.approx(off, rel=1e-9)
        assert m["npm_max_error"] == pytest.approx(off, rel=1e-9)
        assert m["anpm_rms"] == pytest.approx(1e-4, rel=1e-9)
    pooled = report.pooled_prediction(PredictionSection(run))
    assert pooled["npm_rms"] == pytest.approx(math.sqrt(np.mean([o**2 for _, o in RATES])))


def test_against_the_measured_strain_the_noise_is_the_floor() -> None:
    pooled = report.pooled_prediction(PredictionSection(_run(prediction_run(noise=4e-4), "x")))
    assert pooled["anpm_rms"] == pytest.approx(1e-4, rel=1e-9)
    assert pooled["measured_floor_rms"] == pytest.approx(4e-4, rel=1e-9)
    assert pooled["anpm_rms_measured"] == pytest.approx(math.hypot(1e-4, 4e-4), rel=1e-9)
    # A bench log (no true strain): the measured strain is the reference, no floor is known.
    bench = report.pooled_prediction(PredictionSection(_run(prediction_run(true=False), "x")))
    assert math.isnan(bench["measured_floor_rms"])
    assert bench["anpm_rms_measured"] == bench["anpm_rms"] == pytest.approx(1e-4, rel=1e-9)
    _, rows = report.summary_rows(
        report.ReportSections(prediction=PredictionSection(_run(prediction_run(noise=4e-4), "x")))
    )
    floor = next(r for r in rows if r[0].startswith("floor of any prediction"))
    assert floor[2] == "0.000400"


# -- identification: curves from the log, networks from the attached model -------------------


def _weights(level: float, kind: str) -> list[float]:
    sign = -1.0 if kind == "fod" else 1.0
    return [
        0.25 * sign,
        0.2 * sign,
        -0.25 * sign * 70,
        -0.2 * sign * 75,
        -0.02,
        -0.01,
        0.035 - 0.0001 * level,
    ]


def identification_run(d: float = 2e-4, curves: int = 3) -> tuple[Messages, dict[str, Any]]:
    """FOD i: temperature up to a peak then down; FOA i: down to a trough then up; the logged
    strain is the network's value + d (-1)^k from the turning point on."""
    rows, k = [], 0
    model: dict[str, Any] = {"format": "smactl-model", "fod": {"curves": []}, "foa": {"curves": []}}
    for kind in ("fod", "foa"):
        for i in range(curves):
            level = 0.15 + 0.1 * i
            w = _weights(level, kind)
            model[kind]["curves"].append(
                {"level_c": 40.0 + i, "level_current_a": level, "weights": w}
            )
            peak = 80.0 + 5 * i if kind == "fod" else 50.0 - 5 * i
            rest = 30.0 if kind == "fod" else 110.0
            temps = np.concatenate([np.linspace(rest, peak, 50), np.linspace(peak, rest, 80)[1:]])
            for j, temp in enumerate(temps):
                after = j >= 49
                y = float(mlp_value(w, temp)) + (d * (-1) ** k if after else 0.01)
                rows.append(
                    {
                        "t": k * TS,
                        "temperature_c": float(temp),
                        "strain": y,
                        "strain_true": y,
                        "mode": f"identify-{kind}-{i}",
                        "setpoint": None,
                    }
                )
                k += 1
    model["fod"]["curves"].reverse()  # stored order does not matter: sorted by level
    return _periods("wire", rows), model


def test_for_curves_start_at_the_turning_point_and_fit_in_closed_form() -> None:
    msgs, model = identification_run(d=2e-4)
    run = RunData.from_messages(
        msgs, {"run": {"experiment": "identification"}}, {"model.json": json.dumps(model).encode()}
    )
    curves = report.for_curves_from_run(run)
    assert [(c.kind, c.index) for c in curves] == [
        ("fod", 0),
        ("fod", 1),
        ("fod", 2),
        ("foa", 0),
        ("foa", 1),
        ("foa", 2),
    ]
    for c in curves:
        assert len(c.temperature_c) == 80
        assert c.temperature_c[0] == max(c.temperature_c) if c.kind == "fod" else True
        assert c.temperature_c[0] == min(c.temperature_c) if c.kind == "foa" else True
    m = metrics_for_run(run)
    assert m["curves"] == 6
    assert m["fit_rms_mean"] == pytest.approx(2e-4, rel=1e-9)
    assert m["fit_rms_max"] == pytest.approx(2e-4, rel=1e-9)


def test_identification_without_model_reports_no_fit() -> None:
    msgs, _ = identification_run()
    m = metrics_for_run(_run(msgs, "identification"))
    assert m["curves"] == 6 and math.isnan(m["fit_rms_mean"])


# -- kinds ---------------------------------------------------------------------------------


def test_kind_is_inferred_from_metadata_or_signals() -> None:
    steps = steps_run(0.5, 0.3, 4.0)
    assert report.infer_kind(_run(steps, "steps")) == "steps"
    assert report.infer_kind(RunData.from_messages(steps)) == "steps"
    sine = sine_run(1e-3)
    assert report.infer_kind(_run(sine, "sine-0.05hz-disturbed")) == "tracking"
    assert report.infer_kind(RunData.from_messages(sine)) == "tracking"
    assert report.infer_kind(RunData.from_messages(prediction_run(20))) == "prediction"
    assert report.infer_kind(RunData.from_messages(identification_run()[0])) == "identification"
    with pytest.raises(ValueError, match="kind must be one of"):
        metrics_for_run(RunData.from_messages(steps), kind="bogus")


# -- the report ----------------------------------------------------------------------------


def _table_rows(text: str) -> dict[str, list[str]]:
    """First-column label -> the other cells, for every markdown table row."""
    out = {}
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| ---"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            out.setdefault(cells[0], cells[1:])
    return out


def demo_sections(tmp: Path | None = None) -> ReportSections:
    """Synthetic demo: identification, open loop, steps and a disturbed sine, two controllers.
    With `tmp`, every run goes through an MCAP file on disk and back."""
    ident, model = identification_run()
    parts = {
        "identification--none": (ident, "identification"),
        "open-loop-random--none": (prediction_run(), "open-loop-random"),
        "steps--anpmpc": (steps_run(0.5, 0.3, 4.0), "steps"),
        "steps--pid": (steps_run(1.0, 0.25, 5.0), "steps"),
        "sine-0.05hz-disturbed--anpmpc": (sine_run(0.0012 * math.sqrt(2)), "sine-0.05hz-disturbed"),
        "sine-0.05hz-disturbed--pid": (sine_run(0.003 * math.sqrt(2)), "sine-0.05hz-disturbed"),
    }
    runs = {}
    for name, (msgs, exp) in parts.items():
        meta = {"run": {"experiment": exp, "backend": "sim"}}
        att = {"model.json": json.dumps(model).encode()}
        if tmp is None:
            runs[name] = RunData.from_messages(msgs, meta, att, source=f"{name}.mcap")
        else:
            path = write_mcap(tmp / f"{name}.mcap", msgs, meta, att)
            runs[name] = RunData.from_mcap(path)
    return ReportSections(
        title="smactl demo",
        identification=IdentificationSection(runs["identification--none"]),
        prediction=PredictionSection(runs["open-loop-random--none"]),
        experiments=[
            ExperimentRun(n.split("--")[0], n.split("--")[1], r)
            for n, r in runs.items()
            if n.split("--")[1] != "none"
        ],
    )


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "out"
    path = report.write_report(out, demo_sections())
    assert path == out / "report.md"
    return path


def test_report_table_has_the_closed_form_numbers(demo_report: Path) -> None:
    text = demo_report.read_text()
    rows = _table_rows(text)
    header = next(line for line in text.splitlines() if line.startswith("| metric"))
    assert header == "| metric | thesis | smactl ANPMPC | PID |"
    a, p = steps_expected(0.5, 0.3, 4.0), steps_expected(1.0, 0.25, 5.0)
    for key in (
        "rms",
        "max_error",
        "settling_time_s_mean",
        "settling_time_s_max",
        "settled_rms",
        "current_rms_a",
        "energy_j",
    ):
        assert rows[report.label(key, "steps")][1:] == [fmt(key, a[key]), fmt(key, p[key])], key
    assert rows["steps: RMS error (strain)"][0] == "0.0007"
    assert rows["steps: settling time, mean (s)"][1:] == ["1.50", "3.00"]
    assert rows["steps: current RMS (mA)"][1:] == ["300.0", "250.0"]
    assert rows["steps: Joule energy (J)"][1:] == ["10.789", "9.366"]
    dist = "sine-0.05hz-disturbed: RMS error (strain)"
    assert rows[dist] == ["0.0012", "0.001200", "0.003000"]
    assert rows["sine-0.05hz-disturbed: max error (strain)"][1:] == ["0.001697", "0.004243"]
    assert rows["sine-0.05hz-disturbed: Joule energy (J)"][1:] == ["n/a", "n/a"]
    assert "sine-0.05hz-disturbed: settling time, mean (s)" not in rows
    npm = math.sqrt(np.mean([o**2 for _, o in RATES]))
    assert rows["NPM open loop, RMS error (strain) [model]"] == ["0.0085", fmt("rms", npm), "—"]
    assert rows["ANPM one step ahead, RMS error (strain) [model]"] == ["0.0001", "0.000100", "—"]
    assert rows["5 mA/s"][:2] == ["0.008000", "0.008000"]  # the open-loop part table
    assert rows["network fit RMS error to the measured strain, mean (strain)"] == ["0.000200"]


def test_report_figures_exist_and_are_linked(demo_report: Path) -> None:
    out = demo_report.parent
    text = demo_report.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(set(links)) >= 2 + 3 + 2 + 4 * 4
    for name in links:
        png_size(out / name)
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(links)
    for must in (
        "identification-for-curves.png",
        "open-loop-5-ma-s-prediction.png",
        "open-loop-20-ma-s-prediction.png",
        "steps--anpmpc-tracking.png",
        "sine-0.05hz-disturbed--pid-hysteresis.png",
        "steps--pid-current.png",
    ):
        assert must in links


def test_report_html_is_the_same_report_self_contained(demo_report: Path) -> None:
    # Every figure of report.md embedded in report.html, byte for byte; its tables as tables.
    page = demo_report.with_suffix(".html").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", demo_report.read_text())
    embedded = re.findall(r'<img src="data:image/png;base64,([^"]+)"', page)
    assert len(embedded) == len(links)
    for name, data in zip(links, embedded, strict=True):
        assert base64.b64decode(data) == (demo_report.parent / name).read_bytes(), name
    assert page.count("<table>") == demo_report.read_text().count("\n| --- ")
    assert "<title>" in page and 'src="' + links[0] not in page


def test_report_html_escapes_what_the_markdown_quotes(tmp_path: Path) -> None:
    md = tmp_path / "r.md"
    md.write_text("# t\n\n<script>alert(1)</script>\n\n![gone](missing.png)\n")
    page = write_html(md).read_text()
    assert "<script>alert" not in page and "&lt;script&gt;" in page
    assert '<img src="missing.png" alt="gone"' in page  # a missing figure stays a link


def test_report_from_mcap_files_equals_report_from_messages(
    demo_report: Path, tmp_path: Path
) -> None:
    a = demo_report.read_text()
    b = report.write_report(tmp_path / "disk", demo_sections(tmp_path)).read_text()
    assert a == b  # the same numbers, figures and names, whether read from disk or not
    assert "**no**" not in b


def test_a_run_in_parts_gets_rows_per_part_and_the_thesis_beside_its_part() -> None:
    split = (LEVELS[0][1] + LEVELS[1][1]) * TS  # the third level starts the second part
    marks = [
        ("/events", {"t": t, "level": "info", "code": "segment", "message": m, "actuator": "wire"})
        for t, m in ((0.0, "staircase"), (split, "jumps"))
    ]
    run = _run(marks + steps_run(0.5, 0.3, 4.0), "steps")
    _, rows = report.summary_rows(
        report.ReportSections(experiments=[ExperimentRun("steps", "anpmpc", run, "wire")])
    )
    table = {r[0]: r[1:] for r in rows}
    a = run.actuator("wire")
    for part, keep in (("staircase", a.t < split), ("jumps", a.t >= split)):
        err = (a.state["strain_true"] - a.state["setpoint"])[keep]
        got = table[report.label("rms", f"steps, {part}")]
        assert got == [
            "0.0007" if part == "staircase" else "—",
            fmt("rms", np.sqrt(np.mean(err**2))),
            "—",  # the PID column, with no PID run
        ]
        assert report.label("settled_rms", f"steps, {part}") in table
    # The whole run keeps its rows, without the thesis's figure (it is the staircase's).
    assert table["steps: RMS error (strain)"][0] == "—"


def test_figures_drawn_in_two_processes_make_the_same_report(
    demo_report: Path, tmp_path: Path
) -> None:
    two = report.write_report(tmp_path / "two", demo_sections(), workers=2)
    assert two.read_text() == demo_report.read_text()
    assert sorted(p.name for p in two.parent.glob("*.png")) == sorted(
        p.name for p in demo_report.parent.glob("*.png")
    )


def test_report_flags_a_cut_log(tmp_path: Path) -> None:
    msgs = steps_run(0.5, 0.3, 4.0)
    path = write_mcap(tmp_path / "steps--anpmpc.mcap", msgs, {"run": {"experiment": "steps"}})
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    run = RunData.from_mcap(cut)
    text = report.write_report(
        tmp_path / "out", ReportSections(experiments=[ExperimentRun("steps", "anpmpc", run)])
    ).read_text()
    assert "| steps / anpmpc | `cut.mcap` | **no** |" in text
    assert "incomplete log" in text
    rows = _table_rows(text)
    assert rows["steps: RMS error (strain)"][2] == "—"  # no PID run: a dash, not a number


def test_replay_style_report_with_loop_timing(tmp_path: Path) -> None:
    msgs = sine_run(1e-3, n=300)
    msgs += [
        (
            "/loop",
            {
                "t": k * TS,
                "period_us": 30000.0,
                "lateness_us": 10.0 + k % 7,
                "overrun": k == 100,
                "step_us": 90.0,
            },
        )
        for k in range(300)
    ]
    run = _run(msgs, "sine-0.1hz")
    sections = ReportSections(
        experiments=[ExperimentRun("sine-0.1hz", "anpmpc", run)],
        loop_timing=True,
        notes=["replayed bit for bit: yes"],
    )
    text = report.write_report(tmp_path, sections).read_text()
    assert "sine-0.1hz--anpmpc-lateness.png" in text and "> replayed bit for bit: yes" in text
    png_size(tmp_path / "sine-0.1hz--anpmpc-lateness.png")


# -- JSON ------------------------------------------------------------------------------------


def test_figures_json_is_strict_json_with_the_figures() -> None:
    msgs = steps_run(0.5, 0.3, 4.0)
    msgs += [
        (
            "/loop",
            {
                "t": k * TS,
                "period_us": 30000.0,
                "lateness_us": float(k),
                "overrun": k >= 98,
                "step_us": 50.0 + k,
            },
        )
        for k in range(100)
    ]
    msgs += [
        (
            "/events",
            {
                "t": 1.0,
                "level": "error",
                "code": "stale_sensor",
                "message": "x",
                "actuator": "wire",
            },
        ),
        ("/commands", {"t": 1.0, "request": "{}", "accepted": False, "reason": "bad"}),
    ]
    run = _run(msgs, "steps")
    doc = report.figures_json(run)
    text = json.dumps(doc, allow_nan=False)  # raises on nan
    back = json.loads(text)
    fig = back["actuators"]["wire"]
    assert fig["kind"] == "steps" and fig["reference"] == "strain_true"
    want = steps_expected(0.5, 0.3, 4.0)
    assert fig["figures"]["rms"] == pytest.approx(want["rms"], rel=1e-9)
    assert fig["figures"]["settling_time_s_mean"] == pytest.approx(1.5)
    assert back["loop"]["periods"] == 100 and back["loop"]["overruns"] == 2
    assert back["loop"]["lateness_us_max"] == 99.0
    assert back["loop"]["lateness_us_p50"] == pytest.approx(49.5)
    assert back["events"] == {"total": 1, "by_level": {"error": 1}, "by_code": {"stale_sensor": 1}}
    assert back["commands"] == {"total": 1, "refused": 1}
    assert back["experiment"] == "steps" and back["recovered"]["complete"] is True


def test_figures_json_of_an_empty_loop_has_nulls() -> None:
    doc = report.figures_json(_run(sine_run(1e-3, n=50), "sine-0.05hz"))
    json.dumps(doc, allow_nan=False)
    assert doc["loop"]["periods"] == 0 and doc["loop"]["lateness_us_p99"] is None
    assert doc["actuators"]["wire"]["figures"]["energy_j"] is None


def test_fmt_and_labels() -> None:
    assert fmt("rms", 0.00071234) == "0.000712"
    assert fmt("current_rms_a", 0.3) == "300.0"
    assert fmt("rms", float("nan")) == "n/a" and fmt("rms", None) == "n/a"
    assert report.label("rms", "steps") == "steps: RMS error (strain)"
    assert report.label("steps") == "steps"
    assert Window("x").t_start == -math.inf
