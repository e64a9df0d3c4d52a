"""MCAP logging (SPEC section 6): one file per run, chunked, zstd-compressed, `json` messages
with `jsonschema` schemas, readable by the `mcap` library and by Foxglove.

- `schemas`: the topics and their JSON schemas; strict validation of a message or a log.
- `encoding`: a message to and from JSON bytes (missing values left out).
- `run`: a run's log file name, `run` metadata and embedded files.
- `private`: log files created 0640 and log folders 0750, whatever the umask.
- `sink`: one MCAP file being written (header, messages, chunk flushes, summary).
- `writer`: `McapLogger`, the non-blocking logger: a bounded queue and the writer thread.
- `reader`: `read_log`, a linear scan that reads a log cut short by a killed run.

A key whose value is missing (None, or a non-finite number: JSON has no nan) is left out of its
message, so every message is valid against its schema as the `jsonschema` library checks it;
fields that can be missing are the ones the schema does not require, and `read_log` gives them
back as None. (Inside arrays a non-finite number is written as `null`.)

Inside the package: `writer` imports `sink`; `sink`, `schemas` and `reader` import `encoding`
(and `sink` also `run`, `schemas` and `private`); `run` imports `private`; `encoding` and
`private` import no sibling.
"""

from smactl.mcaplog.encoding import decode_message, encode_message
from smactl.mcaplog.reader import LogContents, LoggedMessage, read_log
from smactl.mcaplog.run import LogAttachment, run_log_path, run_metadata, smactl_version
from smactl.mcaplog.schemas import (
    ACTUATOR_CONTROL,
    ACTUATOR_STATE,
    CAMERA_IMAGE,
    CAMERA_MARKERS,
    COMMAND,
    EVENT,
    LOOP,
    SCHEMA_DIALECT,
    SCHEMAS,
    SENSOR_FORCE,
    TOPICS,
    extended_schema,
    schema_for,
    validate_log,
    validate_message,
)
from smactl.mcaplog.writer import McapLogger

__all__ = [
    "ACTUATOR_CONTROL",
    "ACTUATOR_STATE",
    "CAMERA_IMAGE",
    "CAMERA_MARKERS",
    "COMMAND",
    "EVENT",
    "LOOP",
    "SCHEMAS",
    "SCHEMA_DIALECT",
    "SENSOR_FORCE",
    "TOPICS",
    "LogAttachment",
    "LogContents",
    "LoggedMessage",
    "McapLogger",
    "decode_message",
    "encode_message",
    "extended_schema",
    "read_log",
    "run_log_path",
    "run_metadata",
    "schema_for",
    "smactl_version",
    "validate_log",
    "validate_message",
]
