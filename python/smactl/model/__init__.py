"""The model layer: model files and identification, the two ways a wire's model comes to be.

- `files`: model files (SPEC section 4), read, validated (by the core) and written.
- `predict`: a model's predictions of a recorded run (`smactl predict`): open loop, one step,
  N steps, persistence; the figures and the output log.
- `identify`: the identification experiment on a DAQ backend, its log, and the fit of a model
  from it (`smactl.identify` is its documented name); a package, one module per part
  (`schedule`, `thermal`, `logfile`, `data`, `curves`, `openloop`, `fitting`, `run`; its
  `__init__` says what each does and re-exports their names).

May import: `smactl._core`, `smactl.analysis`, `smactl.config`, `smactl.daq`, the MCAP logs
(`smactl.mcaplog`) and run logs (`smactl.runlog`); not the loop, experiments, sensing or the
CLI. The names of `files` are re-exported here (`from smactl.model import load_model,
ModelError, ...`).
"""

from smactl.model.files import (
    FORMAT,
    VERSION,
    ModelError,
    build_model,
    identified_range,
    load_model,
    parse_model,
    save_model,
    with_input,
)

__all__ = [
    "FORMAT",
    "VERSION",
    "ModelError",
    "build_model",
    "identified_range",
    "load_model",
    "parse_model",
    "save_model",
    "with_input",
]
