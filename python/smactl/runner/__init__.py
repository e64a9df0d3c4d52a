"""One control period for every actuator: read the DAQ, step all controllers in one Rust call
(GIL released), command the currents, log state, control and events.

This is the single loop body behind `smactl run` (the daemon paces it on a monotonic clock),
`smactl sim` and `smactl demo` (time advanced by the simulated backend).

- `loop`: `ControlLoop`, the period and the DAQ's failures.
- `checks`: what a reading must pass before a controller may use it (stale, clock, frozen,
  range), `ActuatorSpec` and the limits from the controller settings.
- `messages`: the state and control messages from the record's one definition; a camera
  frame's markers and image messages.
- `latch`: a latched fault (code, detail, when), held until a person clears it.
- `verify`: the heater check (the wire must follow the model's expected change).

Inside the package `loop` imports the others; `messages`, `checks`, `latch` and `verify` import
no sibling.
"""

from smactl.config.modes import MODES
from smactl.runner.checks import PREVIEW_MAX, ActuatorSpec, ActuatorState
from smactl.runner.loop import FAULT_CODES, SLOW_IO_FRACTION, ControlLoop, LogFn

__all__ = [
    "FAULT_CODES",
    "MODES",
    "PREVIEW_MAX",
    "SLOW_IO_FRACTION",
    "ActuatorSpec",
    "ActuatorState",
    "ControlLoop",
    "LogFn",
]
