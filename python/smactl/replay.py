"""`smactl replay`: re-run a log's recorded model and controller on its recorded inputs (SPEC
sections 5 and 6), the project's determinism check and regression tool.

From the log alone (its attachments): the model (`model/ID.json` of a daemon log, `model.json`
of a sim/demo log) and the controller settings (`controller.json`, the full settings of a
sim/demo run, over the `run` metadata's `controller_preset`; or, for a daemon log, the
`[[actuator]]` tables of the attached `config.toml`, resolved as `smactl run` does). Each
actuator's controller is then stepped, period by period, on exactly what the recorded one was
given (`strain`, `setpoint`, `resistance_ohm`, `valid`, `open_loop_a` and, when the reference
was known ahead, `setpoint_preview` of `/sma/ID/state`; after a cleared fault the restart
`reset_c` and the output ramp's `current_cap_a`; a camera's `latency_s`), in
the recorded `mode` (a change of mode is applied before the period it first appears in, as the
loop does) and with the PID gains a `smactl pid` request set (the `pid_gains_changed` event's
`gains`, applied before the period it names, as the loop did; over a what-if's settings too),
and its decisions are compared bit for bit with the recorded ones (`FIELDS`).

JSON keeps floats exactly; a non-finite number is logged as `null`, so a replayed non-finite
value matches a recorded `null`. Logs written before `valid` and `open_loop_a` were logged are
replayed with `valid` derived from the logged fault and `open_loop_a` from the logged command
(exact for open-loop currents inside the limits).

With another model or settings (`model=`, `overrides=`) the same recorded inputs go through the
other controller, open loop (its commands do not reach the recorded plant): the replayed run
is the recorded one with the controller's outputs replaced, so its figures (one implementation:
`smactl.experiments.report`) can be set beside the recorded ones.

Not replayed: a config reload during a daemon run (the controller was rebuilt and reset then;
the replay keeps the first settings and says where the log reloaded).
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from smactl import _core, record
from smactl.config.modes import MODES
from smactl.config.settings import merge
from smactl.experiments.report import figures_json
from smactl.model import ModelError, parse_model
from smactl.progress import Phase
from smactl.runlog import ActuatorData, RunData, RunLogError

PathLike = str | Path

#: The recorded decisions compared bit for bit, in the order a mismatch is reported within a
#: period (`smactl.record`).
FIELDS: tuple[str, ...] = record.REPLAYED
#: Outputs written into the replayed run (state or control topic).
_STATE_OUT = record.OUTPUTS["state"]
_CONTROL_OUT = record.OUTPUTS["control"]
#: Fault codes under which the loop passed `valid = False` (for logs without `valid`).
_INVALID_FAULTS = frozenset(
    {"daq_error", "sensor_missing", "sensor_stale", "sensor_non_finite", "sensor_out_of_range"}
)
#: The modes the controller knows; any other recorded mode is an error.


class ReplayError(ValueError):
    """A log that cannot be replayed (not smactl's, no model, bad settings); says why."""


@dataclass(frozen=True)
class Mismatch:
    """The first recorded decision the replay did not reproduce."""

    actuator: str
    step: int
    t: float
    field: str
    recorded: float
    replayed: float

    def __str__(self) -> str:
        return (
            f"{self.actuator}: step {self.step} (t = {self.t:.6f} s): {self.field} recorded "
            f"{self.recorded!r}, replayed {self.replayed!r}"
        )

    def to_json(self) -> dict[str, Any]:
        """JSON-ready (non-finite values as None)."""
        return {
            "actuator": self.actuator,
            "step": self.step,
            "t": self.t,
            "field": self.field,
            "recorded": self.recorded if math.isfinite(self.recorded) else None,
            "replayed": self.replayed if math.isfinite(self.replayed) else None,
        }


@dataclass
class ActuatorReplay:
    """One actuator's replay: how many periods were stepped and compared, the first mismatch
    (None: bit-exact), how many periods differ, and where its model and settings came from."""

    name: str
    steps: int
    compared: int
    mismatch: Mismatch | None
    differing_steps: int
    model_source: str
    settings_source: str
    preset: str
    settings_json: str
    notes: list[str] = field(default_factory=list)


@dataclass
class ReplayResult:
    """What `replay` found (see the module doc)."""

    source: str
    recorded: RunData
    replayed: RunData
    actuators: dict[str, ActuatorReplay]
    what_if: bool
    open_s: float
    replay_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Periods stepped, all actuators together."""
        return sum(a.steps for a in self.actuators.values())

    @property
    def mismatch(self) -> Mismatch | None:
        """The earliest mismatch of any actuator (by step), or None."""
        found = [a.mismatch for a in self.actuators.values() if a.mismatch is not None]
        return min(found, key=lambda m: (m.step, m.actuator)) if found else None

    @property
    def bit_exact(self) -> bool:
        """Every recorded decision reproduced (meaningful for a plain replay)."""
        return self.mismatch is None

    @property
    def simulated_s(self) -> float:
        """Simulated time replayed: the longest actuator's span of `t`."""
        spans = [0.0]
        for a in self.recorded.actuators.values():
            t = a.t[np.isfinite(a.t)]
            if len(t):
                spans.append(float(t[-1] - t[0]))
        return max(spans)

    @property
    def speed(self) -> float:
        """Simulated seconds replayed per wall-clock second (the stepping, not the opening)."""
        return self.simulated_s / self.replay_s if self.replay_s > 0 else math.inf

    def message(self) -> str:
        """One paragraph for the terminal."""
        lines = []
        if not self.recorded.recovered.complete:
            lines.append(self.recorded.recovered.message)
        head = "what-if replay" if self.what_if else "replay"
        n = self.steps
        sim = f"{self.simulated_s:.1f} s simulated in {self.replay_s:.2f} s"
        m = self.mismatch
        if m is None:
            verdict = (
                "every recorded decision reproduced bit for bit"
                if not self.what_if
                else "the other controller made the same decisions bit for bit"
            )
        else:
            a = self.actuators[m.actuator]
            verdict = f"first difference at {m}; {a.differing_steps} of {a.compared} periods differ"
        lines.append(f"{self.source}: {head} of {n} periods ({sim}): {verdict}")
        lines += self.notes
        for a in self.actuators.values():
            lines += [f"{a.name}: {x}" for x in a.notes]
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """Everything for `smactl replay --json`: the verdict, the first mismatch, speed, and
        the figures of the recorded and the replayed run side by side."""
        m = self.mismatch
        return {
            "source": self.source,
            "what_if": self.what_if,
            "bit_exact": self.bit_exact,
            "mismatch": m.to_json() if m else None,
            "steps": self.steps,
            "simulated_s": self.simulated_s,
            "open_s": self.open_s,
            "replay_s": self.replay_s,
            "speed_sim_s_per_s": self.speed if math.isfinite(self.speed) else None,
            "recovered": {
                "complete": self.recorded.recovered.complete,
                "message": self.recorded.recovered.message,
                "messages": self.recorded.recovered.messages,
            },
            "notes": self.notes,
            "actuators": {
                name: {
                    "steps": a.steps,
                    "compared": a.compared,
                    "differing_steps": a.differing_steps,
                    "mismatch": a.mismatch.to_json() if a.mismatch else None,
                    "model": a.model_source,
                    "settings": a.settings_source,
                    "preset": a.preset,
                    "notes": a.notes,
                }
                for name, a in self.actuators.items()
            },
            "recorded": figures_json(self.recorded),
            "replayed": figures_json(self.replayed),
        }


# -- settings overrides ---------------------------------------------------------------------


def _value(text: str) -> Any:
    """A `--set` value: JSON if it parses (numbers, true/false, quoted strings), else text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """`["mpc.n2=30", "adapt=false"]` -> `{"mpc": {"n2": 30}, "adapt": False}` (a JSON patch
    for the controller settings). ReplayError for an item without `=` or an empty key."""
    patch: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(p.strip() for p in parts):
            raise ReplayError(f"--set {item!r}: expected KEY=VALUE, e.g. mpc.n2=30")
        node = patch
        for p in parts[:-1]:
            nxt = node.setdefault(p.strip(), {})
            if not isinstance(nxt, dict):
                raise ReplayError(f"--set {item!r}: {p!r} is already set to a value")
            node = nxt
        node[parts[-1].strip()] = _value(raw.strip())
    return patch


# -- what the log says about its controllers -------------------------------------------------


@dataclass(frozen=True)
class _Setup:
    model_json: str
    model_source: str
    settings_json: str
    settings_source: str
    preset: str


def _text(run: RunData, name: str) -> str:
    try:
        return run.attachments[name].decode("utf-8")
    except UnicodeDecodeError as e:
        raise ReplayError(f"{run.source}: attachment {name!r} is not UTF-8 text: {e}") from e


def _daemon_settings(run: RunData, actuator: str, model_json: str) -> tuple[str, str, str]:
    """(preset, settings JSON, source) of a daemon log's actuator from its `config.toml`."""
    from smactl.config.schema import ActuatorConfig, DaemonConfig
    from smactl.config.settings import controller_settings

    text = _text(run, "config.toml")
    try:
        data = tomllib.loads(text)
        daemon = DaemonConfig.model_validate(data.get("daemon", {}), context={"env": {}})
        tables = [a for a in data.get("actuator", []) if a.get("name") == actuator]
        if not tables:
            raise ReplayError(f"{run.source}: config.toml has no [[actuator]] {actuator!r}")
        table = {k: v for k, v in tables[0].items() if k != "model"}  # the file may be gone
        act = ActuatorConfig.model_validate(table, context={"env": {}, "period_s": daemon.period_s})
        model = parse_model(model_json, source=f"model/{actuator}.json")
        preset, settings = controller_settings(act, daemon.period_s, model.thermal.ambient_c)
    except ReplayError:
        raise
    except Exception as e:  # TOML, validation or the core refusing the settings
        raise ReplayError(
            f"{run.source}: cannot rebuild the settings of {actuator!r} from the attached "
            f"config.toml: {e}"
        ) from e
    return preset, settings, "config.toml"


def _setup(
    run: RunData, actuator: str, model: PathLike | None, overrides: Mapping[str, Any] | None
) -> _Setup:
    if model is not None:
        try:
            model_json = Path(model).read_text(encoding="utf-8")
            parse_model(model_json, source=str(model))
        except OSError as e:
            raise ReplayError(f"{model}: cannot read model file: {e.strerror or e}") from e
        except ModelError as e:
            raise ReplayError(str(e)) from e
        model_source = str(model)
    else:
        for name in (f"model/{actuator}.json", "model.json"):
            if name in run.attachments:
                model_json, model_source = _text(run, name), f"attachment {name}"
                break
        else:
            raise ReplayError(
                f"{run.source}: no model attached for {actuator!r} (expected model/"
                f"{actuator}.json or model.json; attachments: {run.attachment_names or 'none'})"
            )
    if "controller.json" in run.attachments:
        preset = run.run_info.get("controller_preset", "default")
        settings, source = _text(run, "controller.json"), "attachment controller.json"
    elif "config.toml" in run.attachments:
        preset, settings, source = _daemon_settings(run, actuator, model_json)
        source = f"attachment {source}"
    else:
        raise ReplayError(
            f"{run.source}: no controller settings attached (controller.json or config.toml; "
            f"attachments: {run.attachment_names or 'none'})"
        )
    if overrides:
        try:
            merged = merge(json.loads(settings), dict(overrides))
        except ValueError as e:
            raise ReplayError(f"{run.source}: {source} is not JSON: {e}") from e
        settings, source = json.dumps(merged), f"{source} with {json.dumps(dict(overrides))}"
    try:
        settings = _core.controller_settings(preset, settings)
    except _core.SmactlError as e:
        raise ReplayError(f"controller settings refused by the core ({source}): {e}") from e
    return _Setup(model_json, model_source, settings, source, preset)


# -- stepping ---------------------------------------------------------------------------------


def _inputs(a: ActuatorData) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(valid, open_loop_a, notes) as the loop passed them; derived for older logs."""
    notes = []
    s = a.state
    if "valid" in s and s["valid"].dtype == bool:
        valid = s["valid"]
    else:
        valid = np.array([f not in _INVALID_FAULTS for f in s["fault"]], dtype=bool)
        notes.append("log without `valid`: derived from the logged fault")
    if "open_loop_a" in s and not np.isnan(s["open_loop_a"]).all():
        open_loop = s["open_loop_a"]
    else:
        open_loop = a.control["command_a"].copy()
        notes.append("log without `open_loop_a`: the logged command used as the open-loop current")
    return valid, open_loop, notes


def _same_float(a: float, b: float) -> bool:
    """Equal, or both nan."""
    return bool(a == b or (math.isnan(a) and math.isnan(b)))


def _same(recorded: np.ndarray, replayed: np.ndarray) -> np.ndarray:
    """Bit-for-bit equality, a recorded null (nan) matching any non-finite replayed value."""
    with np.errstate(invalid="ignore"):
        same = (recorded == replayed) | (~np.isfinite(recorded) & ~np.isfinite(replayed))
    return cast(np.ndarray, same)


def pid_changes(events: Sequence[Mapping[str, Any]], actuator: str) -> dict[int, str]:
    """The PID gains `smactl pid` set on `actuator` during a daemon run, by the period they
    apply from (the loop's count, the `pid_gains_changed` event's `period`), as the JSON the
    core's `set_pid_gains` takes; the last of several before one period wins."""
    out = {}
    for e in events:
        if e.get("code") == "pid_gains_changed" and e.get("actuator") == actuator:
            period, gains = e.get("period"), e.get("gains")
            if isinstance(period, int) and isinstance(gains, Mapping):
                out[period] = json.dumps(dict(gains))
    return out


def _replay_actuator(
    name: str, a: ActuatorData, setup: _Setup, bar: Phase, retunes: Mapping[int, str]
) -> tuple[ActuatorReplay, ActuatorData]:
    s, c = a.state, a.control
    n = len(a)
    has_state = s["mode"] != ""
    has_control = np.isfinite(c["mpc_iterations"])
    notes: list[str] = []
    gaps = np.flatnonzero(~has_state)
    stop = int(gaps[0]) if len(gaps) else n
    if stop < n:
        notes.append(
            f"no state message (the controller's inputs) at step {stop} (t = {a.t[stop]:.3f} s):"
            f" replayed the {stop} periods before it"
        )
    valid, open_loop, more = _inputs(a)
    notes += more
    ctl = _core.Controller(setup.model_json, setup.settings_json, setup.preset)
    strain, setp, res, modes = s["strain"], s["setpoint"], s["resistance_ohm"], s["mode"]
    preview = s.get("setpoint_preview")
    nan = np.full(n, np.nan)
    resets, caps = s.get("reset_c", nan), s.get("current_cap_a", nan)
    latency = s.get("latency_s", nan)
    out = {k: np.full(n, np.nan) for k in (*_STATE_OUT, *_CONTROL_OUT)}
    cols = [out[k] for k in (*_STATE_OUT, *_CONTROL_OUT)]
    keys = (*_STATE_OUT, *_CONTROL_OUT)
    step = ctl.step
    mode = None
    cap = math.nan
    for k in range(stop):
        if math.isfinite(resets[k]):  # a cleared fault: the loop restarted the controller
            ctl.reset(float(resets[k]))
        if not _same_float(caps[k], cap):
            cap = float(caps[k])
            ctl.current_cap_a = cap if math.isfinite(cap) else None
        m = str(modes[k])
        if m != mode:
            if m not in MODES:
                raise ReplayError(f"{name}: step {k}: unknown mode {m!r} in the log")
            ctl.mode = m
            mode = m
        if (gains := retunes.get(k)) is not None:
            ctl.set_pid_gains(gains)
        pv = preview[k] if preview is not None else None
        o = step(
            float(strain[k]),
            float(setp[k]),
            float(res[k]),
            bool(valid[k]),
            float(open_loop[k]),
            pv if isinstance(pv, list) else None,
            float(latency[k]),
        )
        for col, key in zip(cols, keys, strict=True):
            col[k] = o[key]
        if k % 1024 == 1023:
            bar.advance(1024)
    bar.advance(stop % 1024)
    rows = np.zeros(n, dtype=bool)
    rows[:stop] = has_control[:stop]
    bad = np.zeros(n, dtype=bool)
    first: Mismatch | None = None
    for key in FIELDS:
        rec = s[key] if key in s else c[key]
        diff = rows & ~_same(rec, out[key])
        bad |= diff
        idx = np.flatnonzero(diff)
        if len(idx) and (first is None or idx[0] < first.step):
            i = int(idx[0])
            first = Mismatch(name, i, float(a.t[i]), key, float(rec[i]), float(out[key][i]))
    replayed = ActuatorData(
        {**s, **{k: out[k] for k in _STATE_OUT}}, {**c, **{k: out[k] for k in _CONTROL_OUT}}
    )
    info = ActuatorReplay(
        name,
        stop,
        int(rows.sum()),
        first,
        int(bad.sum()),
        setup.model_source,
        setup.settings_source,
        setup.preset,
        setup.settings_json,
        notes,
    )
    return info, replayed


def open_log(path: PathLike, progress: bool = False) -> RunData:
    """Reads a log for replay: ReplayError for a file that is not MCAP or not smactl's (no
    `/sma/ID/state` topic), OSError if unreadable."""
    try:
        run = RunData.from_mcap(path, progress=progress)
    except RunLogError as e:
        raise ReplayError(str(e)) from e
    if not run.actuators:
        what = "no messages at all" if run.recovered.messages == 0 else "no /sma/ID/state topic"
        raise ReplayError(
            f"{path}: not a smactl run log ({what}; {run.recovered.message}; attachments: "
            f"{run.attachment_names or 'none'})"
        )
    return run


def replay(
    path: PathLike | RunData,
    model: PathLike | None = None,
    overrides: Mapping[str, Any] | Sequence[str] | None = None,
    progress: bool = False,
) -> ReplayResult:
    """Replays a log (see the module doc). `model`: another model file; `overrides`: a settings
    patch (`{"mpc": {"n2": 30}}`) or `--set` items (`["mpc.n2=30"]`); either makes it a
    what-if replay. ReplayError for a log that cannot be replayed."""
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = parse_overrides(list(overrides))
    start = time.perf_counter()
    run = path if isinstance(path, RunData) else open_log(path, progress)
    open_s = time.perf_counter() - start
    setups = {name: _setup(run, name, model, overrides) for name in run.actuators}
    notes = []
    reloads = [e for e in run.events if e.get("code") == "config_reloaded"]
    if reloads:
        notes.append(
            f"the config was reloaded {len(reloads)} time(s) (first at t = "
            f"{float(reloads[0].get('t') or math.nan):.3f} s); the replay keeps the first "
            "settings, so periods after a reload may differ"
        )
    total = sum(len(a) for a in run.actuators.values())
    t0 = time.perf_counter()
    results: dict[str, ActuatorReplay] = {}
    replayed: dict[str, ActuatorData] = {}
    with Phase("replay", total, "step", enabled=progress) as bar:
        for name, a in run.actuators.items():
            try:
                retunes = pid_changes(run.events, name)
                results[name], replayed[name] = _replay_actuator(
                    name, a, setups[name], bar, retunes
                )
            except _core.SmactlError as e:
                raise ReplayError(f"{run.source}: {name}: the controller refused: {e}") from e
    replay_s = time.perf_counter() - t0
    out = RunData(
        actuators=replayed,
        loop=run.loop,
        events=run.events,
        commands=run.commands,
        metadata=run.metadata,
        attachments=run.attachments,
        other=run.other,
        recovered=run.recovered,
        source=f"{run.source} (replayed)",
    )
    return ReplayResult(
        run.source,
        run,
        out,
        results,
        what_if=model is not None or bool(overrides),
        open_s=open_s,
        replay_s=replay_s,
        notes=notes,
    )
