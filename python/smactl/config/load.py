"""Reading a config: TOML text or a parsed table to a validated `Config`, every problem at once.

`load_config(path)` reads the file, `validate_config(data)` checks what TOML gave: each section
on its own (so one bad table does not hide another's problems), then the checks across tables
(unique names), and raises one `ConfigError` listing them all. Checks that need more than the
file (the backend's module, the model files) are the daemon's (`smactl.daq.plugins.check_config`,
`smactl.loop.daemon.prepare.check`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from smactl.config.parse import parse_toml
from smactl.config.problems import MISSING, ConfigError, Problem, from_validation
from smactl.config.schema import (
    ActuatorConfig,
    Config,
    DaemonConfig,
    DaqConfig,
    SensorConfig,
    cross_check,
)


def validate_config(
    data: Mapping[str, Any],
    *,
    base_dir: Path | None = None,
    env: Mapping[str, str] | None = None,
    source: Path | str | None = None,
) -> Config:
    """Validate a parsed config (a dict as TOML gives it); raise `ConfigError` listing every
    problem. `base_dir` anchors relative paths; `env` replaces `os.environ` for the defaults."""
    context: dict[str, Any] = {"base_dir": base_dir, "env": env}
    problems: list[Problem] = []
    for key, value in data.items():
        if key not in Config.model_fields:
            problems.append(
                Problem(key, value, "unknown section (allowed: daemon, daq, actuator, sensor)")
            )

    def section(key: str, model: type[BaseModel]) -> Any:
        raw = data.get(key, {})
        if not isinstance(raw, Mapping):
            problems.append(Problem(key, raw, f"must be a table ([{key}])"))
            return None
        try:
            return model.model_validate(raw, context=context)
        except ValidationError as err:
            problems.extend(from_validation(err, key, model))
            return None

    daemon = section("daemon", DaemonConfig)
    daq = section("daq", DaqConfig)

    def array(key: str, model: type[BaseModel]) -> list[tuple[int, Any]]:
        raw = data.get(key, [])
        if not isinstance(raw, list):
            problems.append(Problem(key, raw, f"must be an array of tables ([[{key}]])"))
            return []
        good: list[tuple[int, Any]] = []
        for i, item in enumerate(raw):
            prefix = f"{key}[{i}]"
            if not isinstance(item, Mapping):
                problems.append(Problem(prefix, item, "must be a table"))
                continue
            name = item.get("name") if isinstance(item.get("name"), str) else None
            try:
                good.append((i, model.model_validate(item, context=context)))
            except ValidationError as err:
                problems.extend(from_validation(err, prefix, model, name))
        return good

    if daemon is not None:
        context["period_s"] = daemon.period_s
    actuators = array("actuator", ActuatorConfig)
    sensors = array("sensor", SensorConfig)
    # Only an array's tables: `actuator = 1.5` is already a problem above, not a traceback here.
    raw_tables = {
        key: [(i, t) for i, t in enumerate(raw) if isinstance(t, Mapping)]
        if isinstance(raw := data.get(key), list)
        else []
        for key in ("actuator", "sensor")
    }
    problems += cross_check(None, raw_tables["actuator"], raw_tables["sensor"])
    if not data.get("actuator") and not data.get("sensor"):
        problems.append(
            Problem("actuator", MISSING, "at least one [[actuator]] or [[sensor]] is required")
        )
    if problems:
        raise ConfigError(problems, source)
    assert daemon is not None and daq is not None
    return Config(
        daemon=daemon,
        daq=daq,
        actuator=[a for _, a in actuators],
        sensor=[s for _, s in sensors],
    )


def load_config(path: str | os.PathLike[str], env: Mapping[str, str] | None = None) -> Config:
    """Read and validate a TOML config file; raise `ConfigError` with every problem in it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError([Problem("<file>", str(path), f"cannot read: {err}")], path) from err
    data = parse_toml(text, path)
    config = validate_config(data, base_dir=path.resolve().parent, env=env, source=path)
    config.set_file(path.resolve(), text)
    return config
