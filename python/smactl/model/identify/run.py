"""Running the identification: the protocol on an open DAQ backend, paced or simulated
(`run_identification`), recorded to an MCAP log and fitted (`identify`), or all of it on a
simulated wire (`identify_simulated`).

**Recording.** Every period goes to `/sma/ID/state` (the SPEC keys, plus `k`, `command_a` and
`applied_a`), every phase to `/sma/ID/identify`, the settings, thermal parameters and backend to
the attachment `identify.json`, the fitted model to `model.json`. `fit_from_log` rebuilds the
samples from the log alone and gives the same model bit for bit (training is deterministic).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.daq.base import ActuatorSample, DaqBackend, Sample
from smactl.daq.sim import PlantConfig, SimBackend
from smactl.mcaplog import LogAttachment
from smactl.model.identify.data import IdentificationData, Marker
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.fitting import fit
from smactl.model.identify.logfile import (
    LogFn,
    marker_message,
    marker_topic,
    open_log,
    state_message,
    state_topic,
)
from smactl.model.identify.schedule import IdentifySettings, protocol
from smactl.model.identify.thermal import current_range, heat_step, thermal_for_plant


def run_identification(
    daq: DaqBackend,
    actuator: str,
    settings: IdentifySettings,
    thermal: _core.ThermalParams,
    log: LogFn | None = None,
    progress: Callable[[int, int], None] | None = None,
    backend_info: Mapping[str, Any] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> IdentificationData:
    """Runs the protocol on an open backend and returns the recorded samples.

    A simulated backend (`daq.hardware` False) is advanced by `settings.ts` per period, as fast
    as the CPU allows; a hardware backend is paced on `clock` (monotonic) with absolute
    deadlines `t0 + k ts`, so a late period does not shift the ones after it (lateness beyond
    one period is counted in `overruns`). `progress(done, total)` is called about once per
    simulated second. The current is set to zero at the end and on any error.
    """
    settings.validate()
    ts = settings.ts
    blocks = protocol(settings)
    total = sum(len(b.currents) for b in blocks)
    cols = {n: np.full(total, math.nan) for n in ("t", "u", "r", "y", "temp", "y_true", "T_true")}
    markers: list[Marker] = []
    state_t, mark_t = state_topic(actuator), marker_topic(actuator)
    temp, u_prev = thermal.ambient_c, 0.0
    every = max(1, round(1.0 / ts))
    hardware = bool(daq.hardware)
    k, overruns, t0_sample = 0, 0, math.nan
    start = clock()
    try:
        for b in blocks:
            markers.append(Marker(k, b.curve, b.index, b.level_a, b.phase, len(b.currents)))
            # `identify-fod-3` through a curve's schedule (smactl.experiments.report finds curves
            # by it).
            mode = f"identify-{b.curve}-{b.index}" if b.curve else "identify"
            if log:
                log(mark_t, marker_message(b, k, ts))
            for u in b.currents.tolist():
                if hardware and _wait(start + k * ts, ts, clock, sleep):
                    overruns += 1
                sample = daq.read()
                a = _actuator(sample, actuator)
                if k == 0:
                    t0_sample = sample.t
                r = a.resistance_ohm
                t_next = heat_step(thermal, temp, u_prev, r, ts)
                if math.isfinite(t_next):
                    temp = t_next
                tk = (sample.t - t0_sample) if hardware else k * ts
                row = (tk, u_prev, r, a.strain, temp, a.strain_true, a.temperature_true_c)
                for col, v in zip(cols.values(), row, strict=True):
                    col[k] = v
                if log:
                    log(state_t, state_message(k, tk, a, temp, mode, u, u_prev))
                daq.command({actuator: u})
                u_prev = u
                if not hardware:
                    daq.advance(ts)
                k += 1
                if progress and (k % every == 0 or k == total):
                    progress(k, total)
    finally:
        _zero_current(daq, actuator, k == total)
    return IdentificationData(
        settings=settings,
        thermal=thermal,
        actuator=actuator,
        markers=markers,
        t=cols["t"],
        applied_a=cols["u"],
        resistance_ohm=cols["r"],
        strain=cols["y"],
        temperature_c=cols["temp"],
        strain_true=cols["y_true"],
        temperature_true_c=cols["T_true"],
        backend=dict(backend_info or {}),
        overruns=overruns,
    )


def _wait(
    deadline: float, ts: float, clock: Callable[[], float], sleep: Callable[[float], None]
) -> bool:
    """Sleeps until `deadline` on `clock`; True if it had passed by more than a period (an
    overrun). Deadlines are absolute, so a late period does not shift the ones after it."""
    late = clock() - deadline
    if late < 0.0:
        sleep(-late)
    return late > ts


def _actuator(sample: Sample, actuator: str) -> ActuatorSample:
    """The sample of `actuator`, refused when the backend has none."""
    a = sample.actuators.get(actuator)
    if a is None:
        raise IdentifyError(
            f"the backend has no actuator {actuator!r} (it has {sorted(sample.actuators)})"
        )
    return a


def _zero_current(daq: DaqBackend, actuator: str, finished: bool) -> None:
    """Commands zero current, at the end and on any error. Its own failure is raised after a
    finished run only: otherwise the DAQ's failure that stopped the run is already propagating."""
    try:
        daq.command({actuator: 0.0})
    except Exception:
        if finished:
            raise


@dataclass
class Identification:
    """The result of `identify`: the model, the recorded data, where the log went, how long the
    run and the fit took (wall seconds)."""

    model: _core.Model
    data: IdentificationData
    log_path: Path | None
    run_s: float
    fit_s: float


def identify(
    daq: DaqBackend,
    actuator: str,
    settings: IdentifySettings,
    thermal: _core.ThermalParams,
    *,
    log_path: str | Path | None = None,
    backend_info: Mapping[str, Any] | None = None,
    attachments: Sequence[LogAttachment] = (),
    progress: Callable[[int, int], None] | None = None,
    workers: int | None = None,
    fit_progress: Callable[[int, int], None] | None = None,
) -> Identification:
    """Runs the protocol on an open backend and fits the model; with `log_path`, records it all
    to a new MCAP log (refused if the file exists): `run` metadata with experiment
    "identification", the `identify.json` attachment (plus `attachments`, e.g. the config),
    every sample and phase, losslessly, and the fitted model as `model.json`. The model's
    provenance names the log (file name only), so `fit_from_log` on it gives the same file.
    `progress` and `fit_progress`: `(done, total)` of the protocol's periods and of the curves
    trained."""
    info = dict(backend_info or {})
    logger, log = (
        (None, None)
        if log_path is None
        else open_log(log_path, settings, thermal, actuator, info, attachments)
    )
    try:
        t0 = time.perf_counter()
        data = run_identification(daq, actuator, settings, thermal, log, progress, info)
        t1 = time.perf_counter()
        prov = {"log": Path(log_path).name} if log_path is not None else {}
        model = fit(data, prov, workers=workers, progress=fit_progress)
        t2 = time.perf_counter()
        if logger:
            logger.attach(
                LogAttachment("model.json", model.to_json().encode(), "application/json"),
                data.t[-1] if len(data.t) else None,
            )
    finally:
        stats = logger.close() if logger else {"error": None, "dropped": 0}
    if stats["error"] or stats["dropped"]:
        raise OSError(
            f"{log_path}: the log is incomplete (dropped {stats['dropped']}, "
            f"error {stats['error']})"
        )
    return Identification(model, data, Path(log_path) if log_path else None, t1 - t0, t2 - t1)


def identify_simulated(
    plant: str | PlantConfig,
    seed: int,
    settings: IdentifySettings | None = None,
    *,
    actuator: str = "wire",
    log_path: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Identification:
    """`identify` on a simulated wire (a preset name or a `PlantConfig`, noise `seed`), told
    what a datasheet says (`thermal_for_plant`), over the wire's `current_range` unless
    `settings` are given."""

    wire = PlantConfig.of(plant)
    thermal = thermal_for_plant(wire)
    if settings is None:
        lo, hi = current_range(thermal)
        settings = IdentifySettings(i_min_a=lo, i_max_a=hi)
    backend = SimBackend({actuator: replace(wire, seed=seed)})
    try:
        backend.open([actuator])
        return identify(
            backend,
            actuator,
            settings,
            thermal,
            log_path=log_path,
            backend_info={"name": "sim", **wire.info("plant"), "seed": seed},
            progress=progress,
        )
    finally:
        backend.close()
