"""The logs' topics and their JSON schemas (SPEC section 6), and strict validation of a message
or a whole log against them with the `jsonschema` library.

Schemas are Foxglove-compatible (one `type` per field; Foxglove's parser refuses type arrays).
A field that can be missing is one the schema does not require (the writer leaves it out). The
per-period record's schemas come from its one definition, `smactl.record`.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from typing import Any

from smactl import record
from smactl.mcaplog.encoding import decode_message

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_NAME = r"[A-Za-z0-9_-]{1,64}"


def _number(description: str) -> dict[str, str]:
    return {"type": "number", "description": description}


def _schema(
    title: str, description: str, props: dict[str, Any], required: list[str]
) -> dict[str, Any]:
    return {
        "$schema": SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required,
        "additionalProperties": True,
    }


_T = {"type": "number", "description": "seconds since the run began"}

ACTUATOR_STATE = _schema(
    "smactl.ActuatorState",
    "One control period of one SMA actuator: measurements, estimates, setpoint.",
    *record.schema_properties("state"),
)
ACTUATOR_CONTROL = _schema(
    "smactl.ActuatorControl",
    "The controller's decision and its diagnostics for one actuator and period.",
    *record.schema_properties("control"),
)
LOOP = _schema(
    "smactl.Loop",
    "Timing of one control period.",
    {
        "t": _T,
        "period_us": _number(
            "time since the previous period began, microseconds (left out on the first)"
        ),
        "lateness_us": _number("how late this period began against its deadline, microseconds"),
        "overrun": {"type": "boolean", "description": "the period's work exceeded the period"},
        "step_us": _number("time spent in this period's work, microseconds"),
        "log_dropped": {"type": "integer", "description": "log messages dropped so far"},
        "skipped": {
            "type": "integer",
            "description": "periods skipped since the previous one (an overrun's deadlines)",
        },
    },
    ["t", "lateness_us", "overrun", "step_us"],
)
EVENT = _schema(
    "smactl.Event",
    "Something worth knowing: faults, mode changes, reloads, dropped log messages.",
    {
        "t": _T,
        "level": {"type": "string", "description": "debug | info | warning | error | critical"},
        "code": {"type": "string", "description": "machine-readable, e.g. stale_sensor"},
        "message": {"type": "string", "description": "human-readable"},
        "actuator": {"type": "string", "description": "the actuator concerned (left out: none)"},
    },
    ["t", "level", "code", "message"],
)
COMMAND = _schema(
    "smactl.Command",
    "A control-socket request and whether it was accepted.",
    {
        "t": _T,
        "request": {"type": "string", "description": "the request line as received (JSON)"},
        "accepted": {"type": "boolean", "description": "validated and queued for the loop"},
        "reason": {"type": "string", "description": "why it was refused (left out if accepted)"},
        "id": {"type": "string", "description": "the request's id, as text (left out if none)"},
        "cmd": {"type": "string", "description": "the request's cmd (left out if unparsable)"},
    },
    ["t", "request", "accepted"],
)
SENSOR_FORCE = _schema(
    "smactl.SensorForce",
    "One bridge sample of a Nitinol force-sensor channel: strains (3.6) and the lateral tip force "
    "(3.11), F = T (V - offsets - drift). Forces and strains are left out without a calibration.",
    {
        "t": _T,
        "fx_n": _number("lateral tip force along x, N (left out without a calibration)"),
        "fy_n": _number("lateral tip force along y, N (left out without a calibration)"),
        "strain": {
            "type": "array",
            "items": {"type": "number"},
            "description": "strain of each bridge [x1, x2, y1, y2] by (3.6), relative to no "
            "load, fraction (left out without a calibration)",
        },
        "drift_compensated": {
            "type": "boolean",
            "description": "the calibration's warm-up drift model was subtracted",
        },
        "volts": {
            "type": "array",
            "items": {"type": "number"},
            "description": "the four half-bridge voltages as read [x1, x2, y1, y2], V",
        },
        "reference_fx_n": _number("reference F/T sensor, x, N (when the DAQ has one)"),
        "reference_fy_n": _number("reference F/T sensor, y, N (when the DAQ has one)"),
    },
    ["t", "drift_compensated"],
)

CAMERA_MARKERS = _schema(
    "smactl.CameraMarkers",
    "One camera frame measured (thesis section 2.6): the two dots found, the tracked dot's "
    "displacement and the strain, or why the frame is a bad sample.",
    {
        "t": {
            "type": "number",
            "description": "the period it was read in, seconds since the run began",
        },
        "t_capture": _number("when the frame was captured, seconds since the run began"),
        "frame": {"type": "integer", "description": "the frame's number from the camera's first"},
        "ok": {"type": "boolean", "description": "the marker was found (false: a bad sample)"},
        "reason": {
            "type": "string",
            "description": "why the frame is a bad sample (left out if ok)",
        },
        "dots_px": {
            "type": "array",
            "items": {"type": "number"},
            "description": "the dots' undistorted centroids in the region's pixels [x0, y0, x1, "
            "y1] (null where not found)",
        },
        "displacement_mm": _number("the tracked dot's displacement from the reference, mm"),
        "strain": _number("the strain it gives, fraction (left out on a bad sample)"),
        "processing_s": _number("the frame's measurement time (ready minus capture), s"),
        "dropped": {"type": "integer", "description": "frames dropped before it, from the start"},
    },
    ["t", "t_capture", "frame", "ok"],
)
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "description": "the frame's capture time since the run began",
}
CAMERA_IMAGE = _schema(
    "foxglove.CompressedImage",
    "A compressed image (Foxglove's schema; `t`: the period it was read in, s since the run "
    "began).",
    {
        "t": _T,
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "the camera: camera/ID"},
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed image data",
        },
        "format": {"type": "string", "description": "Image format: jpeg or png"},
    },
    ["t", "timestamp", "frame_id", "data", "format"],
)


def extended_schema(
    base: dict[str, Any],
    title: str,
    description: str,
    properties: dict[str, Any],
    required: list[str],
) -> dict[str, Any]:
    """`base` (a topic's schema) with more properties and required keys, under a new title: the
    schema of a log that adds its own keys to a standard topic's messages (an imported
    recording's `/sma/ID/state`), which stay valid under `base` too."""
    return {
        **base,
        "title": title,
        "description": description,
        "properties": {**base["properties"], **properties},
        "required": [*base["required"], *required],
    }


#: Topic patterns and their schemas, exactly the SPEC's table.
TOPICS: list[tuple[re.Pattern[str], dict[str, Any]]] = [
    (re.compile(rf"^/sma/{_NAME}/state$"), ACTUATOR_STATE),
    (re.compile(rf"^/sma/{_NAME}/control$"), ACTUATOR_CONTROL),
    (re.compile(r"^/loop$"), LOOP),
    (re.compile(r"^/events$"), EVENT),
    (re.compile(r"^/commands$"), COMMAND),
    (re.compile(rf"^/sensor/{_NAME}/force$"), SENSOR_FORCE),
    (re.compile(rf"^/camera/{_NAME}/markers$"), CAMERA_MARKERS),
    (re.compile(rf"^/camera/{_NAME}/image$"), CAMERA_IMAGE),
]
SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for _, s in TOPICS}


def schema_for(topic: str) -> dict[str, Any] | None:
    """The JSON schema of a standard topic, or None."""
    for pattern, schema in TOPICS:
        if pattern.match(topic):
            return schema
    return None


def validate_message(
    topic: str, msg: Mapping[str, Any], schema: dict[str, Any] | None = None
) -> None:
    """Check a decoded message against its topic's schema with the `jsonschema` library (no
    leniency: a `null` where a number belongs fails); raise jsonschema.ValidationError."""
    import jsonschema

    schema = schema or schema_for(topic)
    if schema is None:
        raise ValueError(f"no schema for topic {topic!r}")
    jsonschema.Draft202012Validator(schema).validate(dict(msg))


def validate_log(path: str | os.PathLike[str]) -> int:
    """Check every message of a log against the schema it was written with (the log's own
    schema records), strictly, with the `jsonschema` library; the number of messages checked.
    jsonschema.ValidationError (its message naming the topic and message) at the first one that
    is not valid."""
    import jsonschema
    from mcap.reader import make_reader

    validators: dict[int, jsonschema.Draft202012Validator] = {}
    count = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if schema is None:
                continue
            v = validators.get(schema.id)
            if v is None:
                v = validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            msg = decode_message(message.data)
            error = jsonschema.exceptions.best_match(v.iter_errors(msg))
            if error is not None:
                error.message = f"{channel.topic} message {count}: {error.message}: {msg}"
                raise error
            count += 1
    return count
