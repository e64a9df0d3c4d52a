"""The `/sma/ID/state` and `/sma/ID/control` messages of one period, built from the record's
one definition (`smactl.record`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from smactl import record
from smactl.daq.base import ActuatorSample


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
