"""Recordings to fit from (`Recording`, `read_recording`): any smactl log with `/sma/ID/state`,
an imported record (`smactl import`) or a run, as the arrays the fit needs, per period.

Per period `k`: `applied[k]` is the input that flowed over the period before `t[k]` (what the
thermal model steps on to reach `t[k]`, as in `IdentificationData.applied_a`), in the input's
own unit; `strain[k]` is the measured strain, nan where the reading was not valid;
`resistance_ohm[k]` the measured V/I (nan: not measured); `temperature_c[k]` a measured
temperature (nan: none). An imported record gives its `input_applied`; a run its command
(`command_a`) one period later. A PWM record with a logged supply (`supply_v`) gives the duty
that delivers the same power on the model's supply (`supply_scale`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smactl.model.identify.errors import IdentifyError
from smactl.runlog import ActuatorData, RunData

#: Input kinds as a record's metadata names them -> the core's (`thermal.input`).
KINDS = {"current": "current", "voltage": "voltage", "pwm": "pwm", "duty": "pwm", "power": "power"}


@dataclass
class Recording:
    """One record's samples, one per period (see the module doc)."""

    name: str
    source: str
    ts: float
    input_kind: str
    supply_v: float
    held_out: bool
    t: np.ndarray
    applied: np.ndarray
    strain: np.ndarray
    resistance_ohm: np.ndarray
    temperature_c: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def has_temperature(self) -> bool:
        """Whether a measured temperature was logged (enough samples to fit on)."""
        return int(np.isfinite(self.temperature_c).sum()) >= 20


def _floats(a: ActuatorData, key: str) -> np.ndarray | None:
    for cols in (a.state, a.control):
        v = cols.get(key)
        if v is not None and v.dtype.kind in "fc" and np.any(np.isfinite(v)):
            return np.asarray(v, dtype=float)
    return None


def _applied(a: ActuatorData, path: str) -> np.ndarray:
    """The input over the period before each sample (see the module doc)."""
    applied = _floats(a, "input_applied")
    if applied is None:
        applied = _floats(a, "applied_a")
    if applied is not None:
        return applied
    for key in ("input", "command_a"):
        u = _floats(a, key)
        if u is not None:
            return np.concatenate([[0.0], u[:-1]])
    raise IdentifyError(
        f"{path}: no input to fit from (input_applied / input of an imported record, command_a "
        f"of a run); its state has {sorted(a.state)}"
    )


def supply_scale(a: ActuatorData, info: dict[str, str]) -> np.ndarray | None:
    """A PWM record's logged supply as the factor `(Vs(k) / Vs)^2` each period's duty delivers
    its power with, against the model's supply `Vs` (run metadata `supply_v`), per period from
    `t_k` (1 where the supply was not logged that period); None when there is no logged supply.
    A duty times it is the duty of the model's supply that delivers the same power
    (D Vs(k)^2 / R = D (Vs(k) / Vs)^2 Vs^2 / R)."""
    vs = _floats(a, "supply_v")
    if vs is None or KINDS.get(info.get("input_kind", "")) != "pwm":
        return None
    try:
        nominal = float(info.get("supply_v", "nan"))
    except ValueError:
        return None
    if not (math.isfinite(nominal) and nominal > 0):
        return None
    ok = np.isfinite(vs) & (vs > 0)
    return np.where(ok, (np.where(ok, vs, nominal) / nominal) ** 2, 1.0)


def _period(t: np.ndarray, logged: str | None, path: str) -> float:
    if logged is not None:
        try:
            ts = float(logged)
        except ValueError:
            ts = math.nan
        if math.isfinite(ts) and ts > 0:
            return ts
    d = np.diff(t[np.isfinite(t)])
    if d.size == 0 or not np.all(d > 0):
        raise IdentifyError(f"{path}: no control period in its metadata and no rising time")
    return float(np.median(d))


def read_recording(path: str | os.PathLike[str], actuator: str | None = None) -> Recording:
    """One log as a `Recording`; `IdentifyError` names the file and what it lacks."""
    p = str(path)
    run = RunData.read_as(path, IdentifyError)
    if not run.actuators:
        what = (
            "a smactl predict output, not a record: leave it out"
            if run.run_info.get("experiment") == "predict"
            else "not a smactl log"
        )
        raise IdentifyError(f"{p}: no /sma/ID/state topic ({what}); it has {sorted(run.other)}")
    try:
        a = run.actuator(actuator)
    except ValueError as e:
        raise IdentifyError(f"{p}: {e}") from None
    info = run.run_info
    raw_kind = info.get("input_kind", "current")
    kind = KINDS.get(raw_kind)
    if kind is None:
        raise IdentifyError(f"{p}: input kind {raw_kind!r} is not one of {sorted(KINDS)}")
    t = np.asarray(a.t, dtype=float)
    strain = np.asarray(a.state["strain"], dtype=float).copy()
    valid = a.state.get("valid")
    if valid is not None and valid.dtype.kind == "b":
        strain[~valid] = math.nan
    if int(np.isfinite(strain).sum()) < 20:
        raise IdentifyError(f"{p}: fewer than 20 valid strain samples")
    n = t.size
    nan = np.full(n, math.nan)
    res = _floats(a, "resistance_ohm")
    temp = _floats(a, "temperature_measured_c")
    try:
        supply = float(info.get("supply_v", "nan"))
    except ValueError:
        supply = math.nan
    return Recording(
        name=info.get("record", Path(p).stem),
        source=p,
        ts=_period(t, info.get("period_s"), p),
        input_kind=kind,
        supply_v=supply,
        held_out=info.get("held_out", "false") == "true",
        t=t,
        applied=_equivalent(_applied(a, p), supply_scale(a, info)),
        strain=strain,
        resistance_ohm=nan.copy() if res is None else res,
        temperature_c=nan.copy() if temp is None else temp,
    )


def _equivalent(applied: np.ndarray, scale: np.ndarray | None) -> np.ndarray:
    """The applied duty on the model's supply (`supply_scale`; applied[k] flowed over the
    period before t_k, so it takes the supply of period k - 1)."""
    if scale is None:
        return applied
    return np.asarray(applied * np.concatenate([[1.0], scale[:-1]]), dtype=float)


def read_recordings(paths: list[Path], actuator: str | None = None) -> list[Recording]:
    """Several logs; refuses records of different input kinds, supplies or periods (one model
    is fitted in one input unit on one period)."""
    recs = [read_recording(p, actuator) for p in paths]
    first = recs[0]
    for r in recs[1:]:
        if r.input_kind != first.input_kind:
            raise IdentifyError(
                f"{r.source}: a {r.input_kind} input, {first.source} a {first.input_kind} one: "
                "one model is fitted from records of one input kind"
            )
        if not math.isclose(r.ts, first.ts, rel_tol=1e-6):
            raise IdentifyError(
                f"{r.source}: period {r.ts:g} s, {first.source} {first.ts:g} s: import them on "
                "one period (the mapping's period_s)"
            )
        same = (math.isnan(r.supply_v) and math.isnan(first.supply_v)) or math.isclose(
            r.supply_v, first.supply_v, rel_tol=1e-6
        )
        if r.input_kind == "pwm" and not same:
            raise IdentifyError(
                f"{r.source}: supply {r.supply_v:g} V, {first.source} {first.supply_v:g} V"
            )
    return recs
