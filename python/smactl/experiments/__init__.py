"""The experiments layer: the thesis experiments on the simulated wire, the demo, the report.

- `runs`: the experiments (references, default scenarios) and `run`, one closed- or open-loop
  run on `SimBackend` or another simulated backend (its names are re-exported here:
  `smactl.experiments.run`, `.define`, ...).
- `scenarios`: the disturbance scenarios (cooling and load profiles as data, seeded);
  `evaluate`: `smactl evaluate`, a grid of runs against the PID and the oracle floor.
- `demo`: `smactl demo`, identification, every experiment and the sensing demo end to end.
- `report`: figures of a run log and the demo's report; `plots`: its SVG plots.

May import: every layer below the CLI except the loop (`smactl._core`, `smactl.analysis`,
`smactl.config`, `smactl.daq`, `smactl.model`, `smactl.sensing`, the logs, `smactl.runner`).
"""

from smactl.experiments.runs import (
    ACTUATOR,
    CLOSED_LOOP,
    CONTROLLERS,
    EXPERIMENTS,
    JUMP_HOLD_S,
    JUMPS,
    OPEN_LOOP,
    OPEN_LOOP_PATCH,
    ORACLE,
    STAIR_HOLD_S,
    STAIRCASE,
    TS,
    Experiment,
    RunResult,
    apply_disturbances,
    define,
    log_name,
    lossless,
    random_ramps,
    run,
    stage_loads,
    strain_range,
)

__all__ = [
    "ACTUATOR",
    "CLOSED_LOOP",
    "CONTROLLERS",
    "EXPERIMENTS",
    "JUMPS",
    "JUMP_HOLD_S",
    "OPEN_LOOP",
    "OPEN_LOOP_PATCH",
    "ORACLE",
    "STAIRCASE",
    "STAIR_HOLD_S",
    "TS",
    "Experiment",
    "RunResult",
    "apply_disturbances",
    "define",
    "log_name",
    "lossless",
    "random_ramps",
    "run",
    "stage_loads",
    "strain_range",
]
