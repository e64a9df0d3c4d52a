"""The controller modes an actuator runs in (`[[actuator]] mode`, `smactl mode`): here, apart
from the schema, so that the CLI's clients name them without importing pydantic."""

from __future__ import annotations

from typing import Literal

#: Every mode: the ANPMPC, the PID baseline, a commanded input.
MODES: tuple[str, ...] = ("mpc", "pid", "open-loop")
Mode = Literal["mpc", "pid", "open-loop"]
