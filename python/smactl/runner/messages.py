"""The `/sma/ID/state` and `/sma/ID/control` messages of one period, built from the record's
one definition (`smactl.record`); a camera frame's `/camera/ID/markers` and, when it carries
one, its image on `/camera/ID/image` (`foxglove.CompressedImage`)."""

from __future__ import annotations

import base64
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from smactl import record
from smactl.daq.base import ActuatorSample, CameraFrame


@dataclass(frozen=True)
class MessagePlan:
    """Where each field of one topic of the record comes from in a period (from
    `smactl.record`): the loop's `values` (time, mode, what the controller was given), the
    step's output (cast to the logged type), or the DAQ's sample (nan without one)."""

    given: tuple[str, ...]
    outputs: tuple[tuple[str, type], ...]
    sampled: tuple[str, ...]

    @classmethod
    def of(cls, topic: str) -> MessagePlan:
        """The plan of `topic` (`state` or `control`)."""
        given, outputs, sampled = [], [], []
        for f in record.fields(topic):
            if f.source in ("output", "timing"):
                outputs.append((f.name, f.python_type))
            elif f.source == "daq" or (f.source == "input" and hasattr(ActuatorSample, f.name)):
                # What the loop passed on from the sample (strain, resistance) is read from it.
                sampled.append(f.name)
            else:
                given.append(f.name)
        return cls(tuple(given), tuple(outputs), tuple(sampled))

    def message(
        self,
        values: Mapping[str, Any],
        a: ActuatorSample | None,
        out: Mapping[str, Any],
        i: int,
    ) -> dict[str, Any]:
        """Actuator `i`'s message of this period (a given value left out when not given)."""
        msg = {k: values[k] for k in self.given if k in values}
        for k, cast in self.outputs:
            msg[k] = cast(out[k][i])
        for k in self.sampled:  # what the loop says it passed on, else the sample's
            msg[k] = values[k] if k in values else getattr(a, k) if a is not None else math.nan
        return msg


STATE = MessagePlan.of("state")
CONTROL = MessagePlan.of("control")


def camera_messages(
    name: str, frame: CameraFrame, t: float, offset: float
) -> Iterator[tuple[str, dict[str, Any]]]:
    """The log messages of camera `name`'s `frame` read in the period at `t` (s since the run
    began; `offset`: the backend time the run began at): its markers and, if it carries one,
    its image (the timestamp its capture time since the run began, from 0)."""
    t_capture = frame.t_capture - offset
    yield (
        f"/camera/{name}/markers",
        {
            "t": t,
            "t_capture": t_capture,
            "frame": frame.index,
            "ok": frame.ok,
            "reason": frame.reason or None,
            "dots_px": list(frame.dots_px),
            "displacement_mm": frame.displacement_mm,
            "strain": frame.strain,
            "processing_s": frame.processing_s,
            "dropped": frame.dropped,
        },
    )
    if frame.image is None:
        return
    ns = max(round(t_capture * 1e9), 0) if math.isfinite(t_capture) else 0
    yield (
        f"/camera/{name}/image",
        {
            "t": t,
            "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
            "frame_id": f"camera/{name}",
            "data": base64.b64encode(frame.image).decode("ascii"),
            "format": frame.image_format,
        },
    )
