"""A `traj` request's form (pydantic) to a trajectory: `parse_trajectory`, the key at fault
named in its `TrajectoryError`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from smactl.loop.trajectory.shapes import (
    MAX_FILE_BYTES,
    MAX_LEVELS,
    MAX_SAMPLES,
    Ramp,
    Sine,
    Step,
    Table,
    Trajectory,
    TrajectoryError,
    read_csv_file,
)

# -- requests ---------------------------------------------------------------------------------

Num = Annotated[float, Strict()]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class StepSpec(_Spec):
    """`kind = "step"`."""

    kind: Literal["step"]
    levels: list[Num] = Field(min_length=1, max_length=MAX_LEVELS)
    dwell_s: Num = Field(gt=0)
    repeat: Annotated[bool, Strict()] = False


class SineSpec(_Spec):
    """`kind = "sine"`."""

    kind: Literal["sine"]
    offset: Num
    amplitude: Num
    freq_hz: Num = Field(gt=0, le=1000)
    phase_rad: Num = 0.0
    duration_s: Num | None = Field(None, gt=0)


class RampSpec(_Spec):
    """`kind = "ramp"`: give `duration_s` or `rate`."""

    kind: Literal["ramp"]
    start: Num
    end: Num
    duration_s: Num | None = Field(None, gt=0)
    rate: Num | None = Field(None, gt=0, description="units per second")

    @model_validator(mode="after")
    def _one(self) -> RampSpec:
        if (self.duration_s is None) == (self.rate is None):
            raise ValueError("give exactly one of duration_s and rate")
        return self


class FileSpec(_Spec):
    """`kind = "file"`: an absolute CSV path (read by the daemon) or inline `samples`."""

    kind: Literal["file"]
    path: str | None = None
    samples: list[tuple[Num, Num]] | None = Field(None, min_length=1, max_length=MAX_SAMPLES)

    @model_validator(mode="after")
    def _one(self) -> FileSpec:
        if (self.path is None) == (self.samples is None):
            raise ValueError("give exactly one of path and samples")
        if self.path is not None and not Path(self.path).is_absolute():
            raise ValueError(f"path must be absolute (the daemon reads it), got {self.path!r}")
        return self


Spec = Annotated[StepSpec | SineSpec | RampSpec | FileSpec, Field(discriminator="kind")]
_SPEC: TypeAdapter[Any] = TypeAdapter(Spec)


def _why(err: ValidationError) -> str:
    parts = []
    for e in err.errors(include_url=False):
        # loc[0] is the union tag (e.g. "step"); list indices are dropped from the key
        key = ".".join(str(x) for x in e["loc"][1:] if not isinstance(x, int)) or "traj"
        kind = e["type"]
        if kind in ("union_tag_invalid", "union_tag_not_found"):
            key, msg = "kind", "must be one of step, sine, ramp, file"
        elif kind == "missing":
            msg = "required"
        elif kind == "extra_forbidden":
            msg = "unknown key"
        else:
            msg = e["msg"].removeprefix("Value error, ")
        parts.append(f"{key}: {msg}")
    return "; ".join(parts)


def parse_trajectory(spec: Mapping[str, Any]) -> Trajectory:
    """Build a trajectory from its request form (see the module doc); `TrajectoryError` names
    the key at fault. A `file` path is read here (at most MAX_FILE_BYTES)."""
    try:
        s = _SPEC.validate_python(dict(spec))
    except ValidationError as err:
        raise TrajectoryError(_why(err)) from err
    if isinstance(s, StepSpec):
        return Step(tuple(s.levels), s.dwell_s, s.repeat)
    if isinstance(s, SineSpec):
        duration = s.duration_s if s.duration_s is not None else math.inf
        return Sine(s.offset, s.amplitude, s.freq_hz, s.phase_rad, duration)
    if isinstance(s, RampSpec):
        if s.rate is not None:
            return Ramp.with_rate(s.start, s.end, s.rate)
        assert s.duration_s is not None
        return Ramp(s.start, s.end, s.duration_s)
    if s.samples is not None:
        return Table(tuple(t for t, _ in s.samples), tuple(v for _, v in s.samples))
    assert s.path is not None
    try:
        text = read_csv_file(s.path)
    except (OSError, UnicodeDecodeError, TrajectoryError):
        # One message whatever went wrong: the daemon reads on behalf of a client that may not
        # be allowed to know whether the path exists, is readable, or what it is.
        raise TrajectoryError(
            f"path: cannot read {s.path} as a trajectory file (a readable regular file of at "
            f"most {MAX_FILE_BYTES} bytes, UTF-8 CSV)"
        ) from None
    return Table.from_csv(text)
