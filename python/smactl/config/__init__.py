"""The config layer: the daemon's TOML file and the settings derived from it (SPEC section 5).

- `problems`: `Problem` (key, value, reason) and `ConfigError`, how every check reports.
- `paths`: the default control socket and log directory.
- `schema`: the file's sections as pydantic models (every key, default and limit).
- `parse`: TOML text to a dict, a parser's every failure a `Problem` naming line and key.
- `load`: `load_config(path)` / `validate_config(data)`, all of a file's problems at once.
- `settings`: the one settings merge, preset <- file <- config <- command line, for the
  controller, MPC, EKF and PID (`merge`, `merged_patch`, `resolve`, `controller_settings`).
- `models`: which model file an actuator runs (its own, else the built-in one).

A new config key goes into `schema` (and the shipped `data/smactl.example.toml`); a new
controller setting needs nothing here (the core's settings are patched as they are), unless it is
one of smactl's own keys like `mpc.preset`, which `settings.actuator_patch` maps. The backend's
part of `smactl config check` (does `[daq] backend` resolve, are its options valid) lives with
the backends, in `smactl.daq.plugins` (`check_config`, `check_report`).

May import: `smactl._core`, `smactl._lazy`, the standard library and pydantic; nothing else of
smactl (every other layer imports this one). This module re-exports the names the old
`smactl.config` module had, so `from smactl.config import load_config, ConfigError, ...` keeps
working; on first use (`smactl._lazy`), so that `smactl.config.paths` alone imports no pydantic.
"""

from typing import TYPE_CHECKING

from smactl._lazy import exports

if TYPE_CHECKING:
    from smactl.config.load import load_config, validate_config
    from smactl.config.modes import MODES
    from smactl.config.paths import default_log_dir, default_socket_path
    from smactl.config.problems import MISSING, ConfigError, Problem
    from smactl.config.schema import (
        BUILTIN_BACKENDS,
        HARD_MAX_CURRENT_A,
        HARD_MAX_TEMPERATURE_C,
        NAME_RE,
        STRAIN_LIMIT,
        ActuatorConfig,
        Config,
        DaemonConfig,
        DaqConfig,
        SensorConfig,
    )

__getattr__, __dir__ = exports(
    __name__,
    {
        "load": ("load_config", "validate_config"),
        "modes": ("MODES",),
        "paths": ("default_log_dir", "default_socket_path"),
        "problems": ("MISSING", "ConfigError", "Problem"),
        "schema": (
            "BUILTIN_BACKENDS",
            "HARD_MAX_CURRENT_A",
            "HARD_MAX_TEMPERATURE_C",
            "NAME_RE",
            "STRAIN_LIMIT",
            "ActuatorConfig",
            "Config",
            "DaemonConfig",
            "DaqConfig",
            "SensorConfig",
        ),
    },
)

__all__ = [
    "BUILTIN_BACKENDS",
    "HARD_MAX_CURRENT_A",
    "HARD_MAX_TEMPERATURE_C",
    "MISSING",
    "MODES",
    "NAME_RE",
    "STRAIN_LIMIT",
    "ActuatorConfig",
    "Config",
    "ConfigError",
    "DaemonConfig",
    "DaqConfig",
    "Problem",
    "SensorConfig",
    "default_log_dir",
    "default_socket_path",
    "load_config",
    "validate_config",
]
