"""An imported record as smactl's own log: one MCAP file per record, read by the same readers
as a run's (`smactl.runlog`, `smactl.mcaplog.read_log`).

What it holds:

- `run` metadata: backend `import`, experiment `import`, the actuator, the record's name,
  `held_out`, the input's kind and unit (`input_kind`, `input_unit`: the unit of the logged
  `input`, SI; `input_source_unit`: the file's), `supply_v` for a duty, the period, the
  output's quantity and unit, the source files;
- `/sma/ACT/state`, one message per period: the record's fields smactl logs (`t`, `strain`,
  `valid`, `mode` = open-loop, and `current_a`, `voltage_v`, `resistance_ohm`,
  `temperature_measured_c` where the recording has them) and the import's own (`STATE_SCHEMA`):
  `k`, `input` and `input_applied` (the command in its own SI unit: never written as a current
  unless it is one), `output_raw` (the sensor's value in its own unit); for a current input
  also `command_a` / `applied_a` as an identification log has them and `open_loop_a`;
- `/events`: an `import_gap` warning per span without a valid output;
- attachments `import.json` (`ATTACHMENT_FORMAT`: the record's resolved mapping, the strain
  conversion, the re-zeroing, the files' hashes, counts) and `mapping.toml` (the file as
  written).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from smactl.importing.build import ImportedRecord
from smactl.mcaplog import ACTUATOR_STATE, LogAttachment, extended_schema, run_metadata
from smactl.mcaplog.sink import McapSink

#: The `run` metadata's backend and experiment.
BACKEND = "import"
EXPERIMENT = "import"
#: The attachment describing the import, and its format and version.
ATTACHMENT = "import.json"
ATTACHMENT_FORMAT = "smactl-import"
ATTACHMENT_VERSION = 1
#: The attachment holding the mapping file as written.
MAPPING_ATTACHMENT = "mapping.toml"
#: Gap events logged per record at most (the attachment lists every span).
MAX_GAP_EVENTS = 100


def state_topic(actuator: str) -> str:
    """The topic of the per-period state of `actuator`."""
    return f"/sma/{actuator}/state"


def _num(description: str) -> dict[str, str]:
    return {"type": "number", "description": description}


#: JSON schema of an imported log's `/sma/ID/state`: the record's state fields and the import's.
STATE_SCHEMA: dict[str, Any] = extended_schema(
    ACTUATOR_STATE,
    "smactl.ImportedState",
    "One control period of an imported recording: the record's state fields and the driver's "
    "command in its own unit.",
    {
        "k": {"type": "integer", "description": "the period's index in the record"},
        "input": _num(
            "the driver's command from t to t + period, its held value averaged, in the "
            "input's SI unit (run metadata input_kind, input_unit: A, V, duty fraction or W; "
            "left out where the recording has none)"
        ),
        "input_applied": _num("the same over the period before t (left out if not recorded)"),
        "supply_v": _num(
            "pwm: the logged supply voltage from t to t + period, averaged [V] (left out where "
            "not logged; the model's supply is run metadata supply_v)"
        ),
        "output_raw": _num(
            "the output as its sensor gave it, in its own unit (metadata output_unit), at t "
            "(left out where invalid)"
        ),
        "command_a": _num("current input: the current from t to t + period [A]"),
        "applied_a": _num("current input: the current over the period before t [A]"),
    },
    ["k"],
)


def _value(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _column(a: np.ndarray | None, n: int) -> list[float | None]:
    if a is None:
        return [None] * n
    return [_value(float(x)) for x in a]


def messages(rec: ImportedRecord) -> list[dict[str, Any]]:
    """The state messages of a record, one per period."""
    n = rec.t.size
    cols = {
        "input": _column(rec.input, n),
        "input_applied": _column(rec.input_applied, n),
        "strain": _column(rec.strain, n),
        "output_raw": _column(rec.output_raw, n),
        "current_a": _column(rec.current_a, n),
        "voltage_v": _column(rec.voltage_v, n),
        "resistance_ohm": _column(rec.resistance_ohm, n),
        "temperature_measured_c": _column(rec.temperature_c, n),
        "supply_v": _column(rec.supply_v, n),
    }
    valid = rec.valid.tolist()
    current = rec.input_kind == "current"
    out = []
    for k in range(n):
        msg: dict[str, Any] = {"t": float(rec.t[k]), "k": k, "mode": "open-loop"}
        msg["valid"] = bool(valid[k])
        for key, col in cols.items():
            if col[k] is not None:
                msg[key] = col[k]
        if current:
            for key, src in (("command_a", "input"), ("open_loop_a", "input")):
                if src in msg:
                    msg[key] = msg[src]
            if "input_applied" in msg:
                msg["applied_a"] = msg["input_applied"]
        out.append(msg)
    return out


def describe(rec: ImportedRecord, mapping_path: Path) -> dict[str, Any]:
    """The `import.json` document of a record."""
    plan = rec.plan
    a, b = rec.strain_map
    return {
        "format": ATTACHMENT_FORMAT,
        "version": ATTACHMENT_VERSION,
        "record": plan.name,
        "held_out": plan.held_out,
        "period_s": rec.period_s,
        "input": {
            "kind": rec.input_kind,
            "unit": rec.input_unit,
            "source_unit": plan.input.unit,
            "supply_v": plan.input.supply_v,
        },
        "output": {
            "quantity": plan.output.quantity,
            "unit": plan.output.unit,
            "strain_per_unit": a,
            "strain_offset": b,
            "zero": plan.output.zero,
            "zero_reference_strain": rec.zero_reference,
        },
        "source_t0_s": rec.t0,
        "mapping_file": str(mapping_path),
        "mapping": plan.resolved(),
        "sources": [{"path": str(s.path), "size": s.size, "sha256": s.sha256} for s in rec.sources],
        "summary": rec.summary(),
    }


def write_log(
    path: Path, rec: ImportedRecord, actuator: str, mapping_path: Path, mapping_text: str
) -> int:
    """Write a record's log at `path` (refused if a file is there); the messages written."""
    plan = rec.plan
    doc = describe(rec, mapping_path)
    meta = run_metadata(
        BACKEND,
        experiment=EXPERIMENT,
        actuator=actuator,
        record=plan.name,
        held_out=str(plan.held_out).lower(),
        input_kind=rec.input_kind,
        input_unit=rec.input_unit,
        input_source_unit=plan.input.unit,
        supply_v=plan.input.supply_v,
        period_s=rec.period_s,
        output_quantity=plan.output.quantity,
        output_unit=plan.output.unit,
        source=", ".join(str(s.path) for s in rec.sources),
        source_format=plan.format,
        mapping=str(mapping_path),
        description=plan.description,
    )
    attachments = [
        LogAttachment(ATTACHMENT, json.dumps(doc, indent=1).encode(), "application/json"),
        LogAttachment(MAPPING_ATTACHMENT, mapping_text.encode(), "application/toml"),
    ]
    topic = state_topic(actuator)
    output = plan.output.column or f"{plan.output.topic}:{plan.output.field}"
    sink = McapSink.offline(path, meta, attachments, topic, STATE_SCHEMA)
    try:
        for msg in messages(rec):
            sink.write(topic, msg)
        spans = rec.invalid_spans()
        for first, last in spans[:MAX_GAP_EVENTS]:
            sink.write(
                "/events",
                {
                    "t": first,
                    "level": "warning",
                    "code": "import_gap",
                    "message": f"no valid output from t = {first:.3f} to {last:.3f} s (a gap "
                    f"or nan in output {output!r}, not interpolated over)",
                    "actuator": actuator,
                },
            )
        if len(spans) > MAX_GAP_EVENTS:
            sink.write(
                "/events",
                {
                    "t": float(rec.t[-1]),
                    "level": "warning",
                    "code": "import_gap",
                    "message": f"{len(spans) - MAX_GAP_EVENTS} more span(s) without a valid "
                    f"output ({ATTACHMENT} lists them all)",
                    "actuator": actuator,
                },
            )
        sink.finish()
        return sink.written
    finally:
        sink.close()
