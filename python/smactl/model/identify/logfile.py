"""The identification log: what it holds besides its samples' values (the `run` metadata's
experiment, the topics and JSON schemas of the per-period state and of the phase markers, the
`identify.json` attachment), and a new one opened with them for writing, losslessly
(`open_log`). `run` writes the messages, `data` reads a log back."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from smactl import _core
from smactl.daq.base import ActuatorSample
from smactl.mcaplog import ACTUATOR_STATE, LogAttachment, McapLogger, run_metadata
from smactl.model.identify.schedule import PHASES, Block, IdentifySettings

#: A logging sink: `log(topic, message)`.
LogFn = Callable[[str, Mapping[str, Any]], None]

#: Logger queue capacity (messages) during identification.
_QUEUE = 1 << 15

#: `experiment` of the log's `run` metadata.
EXPERIMENT = "identification"
#: Name of the attachment that holds the settings, thermal parameters and backend description.
ATTACHMENT = "identify.json"
#: The attachment's `format` and `version`: a log is read back only if both match.
ATTACHMENT_FORMAT = "smactl-identify"
ATTACHMENT_VERSION = 1


def marker_topic(actuator: str) -> str:
    """The topic of the phase markers of `actuator`."""
    return f"/sma/{actuator}/identify"


def state_topic(actuator: str) -> str:
    """The topic of the per-period state of `actuator`."""
    return f"/sma/{actuator}/state"


#: JSON schema of the phase markers (Foxglove-compatible: one type per field).
MARKER_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "smactl.IdentifyPhase",
    "description": "Identification: a phase of the current schedule begins at sample k.",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "seconds since the run began"},
        "k": {"type": "integer", "description": "index of the first sample of the phase"},
        "curve": {"type": "string", "description": "fod | foa (left out: not a curve's phase)"},
        "index": {"type": "integer", "description": "the curve's index in its family"},
        "level_a": {
            "type": "number",
            "description": "the curve's reversal current, A (left out: not a curve's phase)",
        },
        "phase": {"type": "string", "description": " | ".join(PHASES)},
        "current_a": {"type": "number", "description": "commanded current at the phase end, A"},
        "samples": {"type": "integer", "description": "periods in the phase"},
    },
    "required": ["t", "k", "index", "phase", "current_a", "samples"],
    "additionalProperties": True,
}


#: JSON schema of an identification log's `/sma/ID/state`: the record's state fields (SPEC
#: section 6) and the three an open-loop identification adds per sample.
STATE_SCHEMA: dict[str, Any] = {
    **ACTUATOR_STATE,
    "title": "smactl.IdentifyState",
    "description": "One sample of an identification run: the record's state fields and the "
    "sample's index and currents.",
    "properties": {
        **ACTUATOR_STATE["properties"],
        "k": {"type": "integer", "description": "the sample's index in the run"},
        "command_a": {
            "type": "number",
            "description": "current commanded at this sample, for the next period [A]",
        },
        "applied_a": {
            "type": "number",
            "description": "current that flowed during the period before this sample [A]",
        },
    },
    "required": [*ACTUATOR_STATE["required"], "k", "command_a", "applied_a"],
}


def marker_message(block: Block, k: int, ts: float) -> dict[str, Any]:
    """The phase marker (`MARKER_SCHEMA`) of `block`, run from sample `k` on."""
    return {
        "t": k * ts,
        "k": k,
        "curve": block.curve,
        "index": block.index,
        "level_a": block.level_a,
        "phase": block.phase,
        "current_a": float(block.currents[-1]),
        "samples": len(block.currents),
    }


def state_message(
    k: int,
    t: float,
    a: ActuatorSample,
    temperature_c: float,
    mode: str,
    command_a: float,
    applied_a: float,
) -> dict[str, Any]:
    """The state (`STATE_SCHEMA`) of sample `k` at `t`: what the backend measured (`a`), the
    temperature estimate, the schedule's `mode`, the current commanded now and the one that
    flowed before. An open-loop run predicts nothing and has no setpoint."""
    return {
        "t": t,
        "k": k,
        "current_a": a.current_a,
        "voltage_v": a.voltage_v,
        "resistance_ohm": a.resistance_ohm,
        "strain": a.strain,
        "temperature_c": temperature_c,
        "strain_pred": math.nan,
        "setpoint": math.nan,
        "mode": mode,
        "strain_true": a.strain_true,
        "temperature_true_c": a.temperature_true_c,
        "command_a": command_a,
        "applied_a": applied_a,
    }


def settings_attachment(
    settings: IdentifySettings,
    thermal: _core.ThermalParams,
    actuator: str,
    backend: Mapping[str, Any] | None = None,
) -> LogAttachment:
    """The `identify.json` attachment: settings, thermal parameters, actuator and backend."""
    doc = {
        "format": ATTACHMENT_FORMAT,
        "version": ATTACHMENT_VERSION,
        "actuator": actuator,
        "settings": settings.to_dict(),
        "thermal": json.loads(thermal.to_json()),
        "backend": dict(backend or {}),
    }
    return LogAttachment(ATTACHMENT, json.dumps(doc, indent=1).encode(), "application/json")


def open_log(
    path: str | Path,
    settings: IdentifySettings,
    thermal: _core.ThermalParams,
    actuator: str,
    info: Mapping[str, Any],
    attachments: Sequence[LogAttachment] = (),
) -> tuple[McapLogger, LogFn]:
    """A new identification log at `path` (refused if the file exists) and the log function
    that writes to it without losing a message: `run` metadata with experiment
    "identification" and the backend's `info`, the `identify.json` attachment (plus
    `attachments`), and the schemas of the two topics."""
    meta = run_metadata(
        str(info.get("name", "unknown")),
        experiment=EXPERIMENT,
        actuator=actuator,
        **{k: v for k, v in info.items() if k != "name"},
    )
    logger = McapLogger(
        path,
        run=meta,
        attachments=[settings_attachment(settings, thermal, actuator, info), *attachments],
        queue_size=_QUEUE,
        extra_topics={
            marker_topic(actuator): MARKER_SCHEMA,
            state_topic(actuator): STATE_SCHEMA,
        },
    )
    return logger, _lossless(logger, _QUEUE)


def _lossless(logger: McapLogger, queue_size: int) -> LogFn:
    """A log function that never loses a message: every 1024 messages, when the logger's queue
    is more than half full, it waits for the writer (`flush`). Identification must keep every
    sample, and on a simulated backend nothing else waits for us; the queue therefore never
    fills, so nothing is dropped (or counted as dropped)."""
    count = 0

    def log(topic: str, msg: Mapping[str, Any]) -> None:
        nonlocal count
        count += 1
        if count % 1024 == 0 and logger.stats()["queued"] > queue_size // 2:
            logger.flush(timeout=60.0)
        if not logger.log(topic, msg):
            raise OSError(f"log writer failed: {logger.error or 'message dropped'}")

    return log
