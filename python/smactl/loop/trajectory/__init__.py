"""Reference trajectories for `smactl traj`: step, sine, ramp and file (a table), each a pure
function of the time since it started, `tau` (s).

Before the start (`tau < 0`, or `tau` nan) every trajectory gives its initial value; after its
duration it holds its final value. `bounds()` is a range containing every value the trajectory
can take, so a request can be checked against the configured setpoint range before it is
accepted. `values(taus)` is the vectorised form (NumPy), for simulations.

Request form (the `traj` request of the control socket, docs/protocol.md):

- `{"kind": "step", "levels": [0.01, 0.03, 0.02], "dwell_s": 10, "repeat": false}`
- `{"kind": "sine", "offset": 0.02, "amplitude": 0.01, "freq_hz": 0.05, "phase_rad": 0,
  "duration_s": null}`
- `{"kind": "ramp", "start": 0.0, "end": 0.03, "duration_s": 20}` (or `"rate": 0.0015` per s)
- `{"kind": "file", "path": "/abs/path.csv"}` or `{"kind": "file", "samples": [[t, v], ...]}`:
  linear interpolation between samples; CSV with two columns `t,value`, `#` comments and an
  optional header line.

Parts: `shapes` (the trajectories and the CSV reader: no NumPy or pydantic at import, for the
`smactl traj` client) and `request` (a request's form checked with pydantic), whose
`parse_trajectory` is imported on first use (`smactl._lazy`).
"""

from typing import TYPE_CHECKING

from smactl._lazy import exports
from smactl.loop.trajectory.shapes import (
    MAX_FILE_BYTES,
    MAX_LEVELS,
    MAX_SAMPLES,
    MIN_DWELL_S,
    Ramp,
    Sine,
    Step,
    Table,
    Trajectory,
    TrajectoryError,
    read_csv_file,
)

if TYPE_CHECKING:
    from smactl.loop.trajectory.request import parse_trajectory

__getattr__, __dir__ = exports(__name__, {"request": ("parse_trajectory",)})

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_LEVELS",
    "MAX_SAMPLES",
    "MIN_DWELL_S",
    "Ramp",
    "Sine",
    "Step",
    "Table",
    "Trajectory",
    "TrajectoryError",
    "parse_trajectory",
    "read_csv_file",
]
