"""The DAQ layer: backends, how currents go out and samples come in.

- `base`: the interface (`DaqBackend`, `Sample`, ...), the stable module for plugin authors.
- `sim` (the simulated wire, with `shaft`, the simulated sensorized shaft its bridges read),
  `can` (python-can + cantools, with `emulator`, a simulated CAN bus), `replay` (an MCAP log),
  `fault` (any of them broken on a schedule, the way real DAQs break).
- `plugins`: backends by name (built-in or a user's `module:Class`), their `[daq.options]`
  and the backend's part of `smactl config check`.

A new backend is a module here plus its name in `plugins.BUILTIN` (or a user's own package).

May import: `smactl._core`, `smactl.config`, the logs (`smactl.runlog`); nothing above.
"""

from smactl.daq.base import ActuatorSample, BridgeSample, DaqBackend, DaqError, Sample

__all__ = ["ActuatorSample", "BridgeSample", "DaqBackend", "DaqError", "Sample"]
