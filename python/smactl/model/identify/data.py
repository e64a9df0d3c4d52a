"""The data of an identification run (`IdentificationData`: samples, phase markers, settings,
thermal parameters), as the run returns it or as `read_identification_log` reads it back from
the run's log, refusing a log that does not reproduce it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl.mcaplog import LogContents, read_log
from smactl.model.identify.errors import IdentifyError
from smactl.model.identify.logfile import (
    ATTACHMENT,
    ATTACHMENT_FORMAT,
    ATTACHMENT_VERSION,
    EXPERIMENT,
    marker_topic,
    state_topic,
)
from smactl.model.identify.schedule import IdentifySettings, protocol
from smactl.model.identify.thermal import estimate_temperatures, thermal_from_json


@dataclass(frozen=True)
class Marker:
    """A phase of the schedule as it was run: it began at sample `k`."""

    k: int
    curve: str | None
    index: int
    level_a: float
    phase: str
    samples: int


@dataclass
class IdentificationData:
    """Everything `fit` needs: the samples, the phases, the thermal parameters, the settings.

    Per sample `k`: `applied_a[k]` is the current that flowed during the period before it
    (`u(k-1)`), `resistance_ohm[k]` the measured V/I, `strain[k]` the measured strain,
    `temperature_c[k]` the estimate.
    """

    settings: IdentifySettings
    thermal: _core.ThermalParams
    actuator: str
    markers: list[Marker]
    t: np.ndarray
    applied_a: np.ndarray
    resistance_ohm: np.ndarray
    strain: np.ndarray
    temperature_c: np.ndarray
    strain_true: np.ndarray
    temperature_true_c: np.ndarray
    backend: dict[str, Any] = field(default_factory=dict)
    overruns: int = 0


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def _default_attachment(contents: LogContents) -> dict[str, Any] | None:
    """For a log recorded by `run_identification` through another logger (experiment
    "identification", phase markers, but no `identify.json`): the default settings and Table 2.1
    on its one actuator. `read_identification_log` then accepts it only if they reproduce its
    sample count and every recorded temperature."""
    if contents.metadata.get("run", {}).get("experiment") != EXPERIMENT:
        return None
    names = {m.topic.split("/")[2] for m in contents.messages if m.topic.endswith("/identify")}
    if len(names) != 1:
        return None
    return {
        "format": ATTACHMENT_FORMAT,
        "version": ATTACHMENT_VERSION,
        "actuator": names.pop(),
        "settings": IdentifySettings().to_dict(),
        "thermal": json.loads(_core.ThermalParams.thesis().to_json()),
        "backend": {"name": contents.metadata["run"].get("backend", "unknown")},
        "assumed": True,
    }


def read_identification_log(path: str | Path) -> IdentificationData:
    """The samples, phases and settings of an identification log (see `identify`).

    Refuses a log that is not an identification, misses samples (gaps in `k`) or whose recorded
    temperatures the recorded thermal parameters do not reproduce."""
    p = Path(path)
    try:
        contents = read_log(p)
    except OSError as e:
        raise IdentifyError(f"{p}: cannot read log: {e.strerror or e}") from e
    doc = _attachment(p, contents)
    settings = IdentifySettings.from_mapping(doc["settings"])
    thermal = thermal_from_json(json.dumps(doc["thermal"]), f"{p}: {ATTACHMENT}: thermal")
    actuator = str(doc["actuator"])
    states = contents.topic(state_topic(actuator))
    marks = contents.topic(marker_topic(actuator))
    if not states or not marks:
        raise IdentifyError(
            f"{p}: no samples of actuator {actuator!r} on {state_topic(actuator)} and "
            f"{marker_topic(actuator)}"
        )
    # Said after each refusal the assumed settings may have caused.
    assumed = (
        " (no identify.json: default settings and Table 2.1 assumed)"
        if contents.attachments.get(ATTACHMENT) is None
        else ""
    )
    _check_samples(p, contents, states, settings, assumed)
    n = len(states)

    def col(key: str) -> np.ndarray:
        return np.fromiter((_num(m.get(key)) for m in states), dtype=float, count=n)

    data = IdentificationData(
        settings=settings,
        thermal=thermal,
        actuator=actuator,
        markers=_markers(p, marks, actuator),
        t=col("t"),
        applied_a=col("applied_a"),
        resistance_ohm=col("resistance_ohm"),
        strain=col("strain"),
        temperature_c=col("temperature_c"),
        strain_true=col("strain_true"),
        temperature_true_c=col("temperature_true_c"),
        backend=dict(doc.get("backend") or {}),
    )
    _check_temperatures(p, data, assumed)
    return data


def _attachment(p: Path, contents: LogContents) -> dict[str, Any]:
    """The log's `identify.json` (or `_default_attachment`), refused unless it is one of this
    format and version."""
    raw = contents.attachments.get(ATTACHMENT)
    if raw is None:
        doc = _default_attachment(contents)
        if doc is None:
            what = contents.metadata.get("run", {}).get("experiment", "no experiment")
            raise IdentifyError(
                f"{p}: not an identification log (no {ATTACHMENT} attachment; run: {what})"
            )
    else:
        try:
            doc = json.loads(raw)
        except json.JSONDecodeError as e:
            raise IdentifyError(f"{p}: {ATTACHMENT}: not JSON: {e}") from e
    if doc.get("format") != ATTACHMENT_FORMAT or doc.get("version") != ATTACHMENT_VERSION:
        raise IdentifyError(
            f"{p}: {ATTACHMENT}: expected format {ATTACHMENT_FORMAT} version "
            f"{ATTACHMENT_VERSION}, got {doc.get('format')!r} version {doc.get('version')!r}"
        )
    return doc


def _check_samples(
    p: Path,
    contents: LogContents,
    states: list[dict[str, Any]],
    settings: IdentifySettings,
    assumed: str,
) -> None:
    """Refuses state messages that are not every sample of the protocol once, in order."""
    n = len(states)
    if any(not isinstance(m.get("k"), int) for m in states):
        raise IdentifyError(
            f"{p}: state messages without a sample index k: not recorded by smactl identify"
        )
    ks = np.fromiter((int(m["k"]) for m in states), dtype=np.int64, count=n)
    if not np.array_equal(ks, np.arange(n)):
        first = int(np.argmax(ks != np.arange(n)))
        raise IdentifyError(
            f"{p}: samples are missing or out of order from k = {first} (a cut or lossy log)"
        )
    expected = sum(len(b.currents) for b in protocol(settings))
    if n != expected or not contents.complete:
        raise IdentifyError(
            f"{p}: the run is incomplete: {n} of {expected} samples"
            + (f" ({contents.error})" if contents.error else "")
            + assumed
        )


def _markers(p: Path, marks: list[dict[str, Any]], actuator: str) -> list[Marker]:
    """The phase markers of the log's marker messages."""
    try:
        return [
            Marker(
                int(m["k"]),
                m.get("curve"),
                int(m["index"]),
                _num(m.get("level_a")),
                str(m["phase"]),
                int(m["samples"]),
            )
            for m in marks
        ]
    except (KeyError, TypeError, ValueError) as e:
        raise IdentifyError(f"{p}: a phase marker on {marker_topic(actuator)} lacks {e}") from e


def _check_temperatures(p: Path, data: IdentificationData, assumed: str) -> None:
    """Refuses recorded temperatures the recorded thermal parameters do not give bit for bit
    (the log was written by something else, or the settings were assumed wrongly)."""
    again = estimate_temperatures(
        data.thermal, data.settings.ts, data.applied_a, data.resistance_ohm
    )
    if not np.array_equal(again, data.temperature_c):
        bad = int(np.argmax(again != data.temperature_c))
        raise IdentifyError(
            f"{p}: the recorded temperature at k = {bad} ({data.temperature_c[bad]}) is not the "
            f"thermal model's ({again[bad]}): the log was not written by this identification"
            + assumed
        )


def is_identification_log(path: str | Path) -> bool:
    """Whether `path` is a recorded identification (its `run` metadata's experiment, or its
    `identify.json` attachment), which `fit_from_log` refits; False for any other log (and
    for a file that cannot be read: the caller's reader says why)."""
    try:
        contents = read_log(path)
    except Exception:
        return False
    if contents.metadata.get("run", {}).get("experiment") == EXPERIMENT:
        return True
    return ATTACHMENT in contents.attachments
