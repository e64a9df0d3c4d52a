"""From the config to what the loop runs: every actuator's model and controller settings and
every sensor's calibration, read and checked before anything is driven (at start, by
`smactl config check`, and on the reload's helper thread); what a reload may not change; and
the log attachments that record them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from smactl import _core
from smactl.config.models import actuator_model, builtin_model_path
from smactl.config.problems import ConfigError, Problem
from smactl.config.schema import INPUT_UNITS, ActuatorConfig, Config
from smactl.config.settings import controller_settings
from smactl.daq.plugins import check_config
from smactl.loop.daemon.preflight import system_problems
from smactl.mcaplog import LogAttachment
from smactl.model import ModelError, parse_model, with_input
from smactl.model.identify.thermalfit import estimate_stall
from smactl.runner import ActuatorSpec
from smactl.sensing.files import CalibrationFile, CalibrationFileError, loads_calibration

__all__ = [
    "PreparedActuator",
    "PreparedSensor",
    "builtin_model_path",
    "check",
    "config_attachment",
    "controller_settings",
    "prepare",
    "prepare_all",
    "prepare_sensors",
    "restart_needed",
]


@dataclass(frozen=True)
class PreparedActuator:
    """One actuator ready for the loop: the runner's spec and the model file's bytes (attached
    to the log)."""

    spec: ActuatorSpec
    model_bytes: bytes
    model_source: str
    #: What the daemon says about the model when it starts (`/events` warnings): a
    #: temperature estimate that cannot move (`estimate_stall`).
    warnings: tuple[str, ...] = ()

    def attachment(self) -> LogAttachment:
        """The model file as the log keeps it (`model/NAME.json`)."""
        return LogAttachment(f"model/{self.spec.name}.json", self.model_bytes, "application/json")


def drive_model(act: ActuatorConfig, text: str, source: str) -> str:
    """The model JSON the actuator runs: the file's, with its input replaced by the config's
    `input` / `supply_v` where set (and that is what the log attaches, so replay agrees)."""
    if act.input is None and act.supply_v is None:
        return text
    kind = act.input or parse_model(text, source).thermal.input
    return with_input(text, kind, act.supply_v, source)


def backend_drive(config: Config, name: str) -> str | None:
    """The driver a built-in backend applies to actuator `name` by its `[daq.options]`: a sim
    plant's `input`, a can channel's `inputs` entry (current when unset); None for any other
    backend (a plugin says nothing of its driver)."""
    options = config.daq.options
    if config.daq.backend == "sim":
        plants = options.get("plants") or {}
        plant = plants.get(name, options.get("default")) or {}
        return str(plant.get("input") or "current") if isinstance(plant, dict) else None
    if config.daq.backend == "can":
        inputs = options.get("inputs") or {}
        return str(inputs.get(name, "current")) if isinstance(inputs, dict) else None
    return None


def input_limits_problem(act: ActuatorConfig, model: _core.Model) -> str | None:
    """Why the actuator's limits do not fit its input (the model's unless the config sets
    one), or None: an input other than current needs u_min / u_max, within its ceiling."""
    kind = model.thermal.input
    unit, ceiling = INPUT_UNITS[kind]
    if kind == "current":
        if act.u_max is not None and act.u_max > ceiling:
            return f"at most {ceiling} A for a current input"
        return None
    if act.u_min is None or act.u_max is None:
        return (
            f"the model's input is {kind}: set u_min and u_max in {unit} (u_min_a / u_max_a "
            "are a current's)"
        )
    if act.u_max > ceiling:
        return f"at most {ceiling} {unit} for a {kind} input"
    return None


def prepare(config: Config) -> list[PreparedActuator]:
    """Every actuator's model and controller settings, checked by building its controller once;
    `ConfigError` lists every problem (key, value, reason), as the config's own checks do."""
    problems: list[Problem] = []
    out: list[PreparedActuator] = []
    builtin = builtin_model_path()
    for i, act in enumerate(config.actuator):
        key = f"actuator[{i}]"
        found = actuator_model(act, i, builtin)
        if isinstance(found, Problem):
            problems.append(found)
            continue
        path, source = found
        try:
            raw = Path(path).read_bytes()
            model = parse_model(raw.decode("utf-8"), source=str(path))
        except (OSError, UnicodeDecodeError, ModelError) as err:
            problems.append(Problem(f"{key}.model", str(path), f"{err} (actuator {act.name!r})"))
            continue
        try:
            model_json = drive_model(act, raw.decode("utf-8"), str(path))
        except ModelError as err:
            problems.append(Problem(f"{key}.input", act.input, f"{err} (actuator {act.name!r})"))
            continue
        if model_json != raw.decode("utf-8"):
            raw = model_json.encode("utf-8")
        running = parse_model(model_json, str(path))
        kind = running.thermal.input
        other = backend_drive(config, act.name)
        if other is not None and other != kind:
            problems.append(
                Problem(
                    f"{key}.input",
                    kind,
                    f"the {config.daq.backend} backend drives actuator {act.name!r} by {other} "
                    f"(its [daq.options]); the actuator's input must be the same",
                )
            )
            continue
        refused = input_limits_problem(act, running)
        if refused is not None:
            problems.append(
                Problem(f"{key}.u_max", act.u_max, f"{refused} (actuator {act.name!r})")
            )
            continue
        try:
            preset, settings = controller_settings(
                act, config.daemon.period_s, model.thermal.ambient_c
            )
            _core.Controller(model_json, settings, preset)
        except _core.SmactlError as err:
            problems.append(
                Problem(key, act.name, f"controller settings refused by the core: {err}")
            )
            continue
        spec = ActuatorSpec(
            name=act.name,
            model_json=model_json,
            settings_json=settings,
            preset=preset,
            mode=act.mode,
            stale_after_s=act.stale_timeout_s,
            frozen_after_s=act.frozen_timeout_s,
            resistance_band_ohm=act.resistance_band(),
            response_timeout_s=act.response_timeout_s,
            response_min_strain=act.response_min_strain,
            temperature_measured_max_c=act.temp_max_c,
            clear_ramp_s=act.clear_ramp_s,
        )
        stall = estimate_stall(running, act.limits()[1], config.daemon.period_s)
        out.append(PreparedActuator(spec, raw, source, () if stall is None else (stall,)))
    if problems:
        raise ConfigError(problems, config.source)
    return out


@dataclass(frozen=True)
class PreparedSensor:
    """One sensor channel ready for the loop: its parsed calibration (None: not calibrated) and
    the file's bytes (attached to the log)."""

    name: str
    switched_on_s: float
    calibration: CalibrationFile | None = None
    data: bytes | None = None
    source: str | None = None

    def attachment(self) -> LogAttachment | None:
        """The calibration file as the log keeps it (`calibration/NAME.json`); None without
        one."""
        if self.data is None:
            return None
        return LogAttachment(f"calibration/{self.name}.json", self.data, "application/json")


def prepare_sensors(config: Config) -> list[PreparedSensor]:
    """Every sensor channel's calibration file, read and validated; `ConfigError` lists every
    problem with the key `sensor[i].calibration` and the file's own key and reason."""
    problems: list[Problem] = []
    out: list[PreparedSensor] = []
    for i, sen in enumerate(config.sensor):
        if sen.calibration is None:
            out.append(PreparedSensor(sen.name, sen.switched_on_s))
            continue
        path = sen.calibration
        try:
            raw = Path(path).read_bytes()
            cal = loads_calibration(raw.decode("utf-8"), str(path))
            cal.chain()  # the core's own checks (bridges, T, drift model)
        except (OSError, UnicodeDecodeError, CalibrationFileError, _core.SmactlError) as err:
            problems.append(
                Problem(f"sensor[{i}].calibration", str(path), f"{err} (sensor {sen.name!r})")
            )
            continue
        out.append(PreparedSensor(sen.name, sen.switched_on_s, cal, raw, str(path)))
    if problems:
        raise ConfigError(problems, config.source)
    return out


def prepare_all(config: Config) -> tuple[list[PreparedActuator], list[PreparedSensor]]:
    """`prepare` and `prepare_sensors` together: one `ConfigError` with the problems of both."""
    problems: list[Problem] = []
    actuators: list[PreparedActuator] = []
    sensors: list[PreparedSensor] = []
    try:
        actuators = prepare(config)
    except ConfigError as err:
        problems += err.problems
    try:
        sensors = prepare_sensors(config)
    except ConfigError as err:
        problems += err.problems
    if problems:
        raise ConfigError(problems, config.source)
    return actuators, sensors


def check(path: str | os.PathLike[str]) -> tuple[Config, list[PreparedActuator]]:
    """`smactl config check`: the config's checks, the backend's, every actuator's model and
    controller settings, every sensor's calibration file, and what `smactl run` will need from
    the system (`preflight`: log directory, socket, CAN bus); `ConfigError` with every
    problem."""
    config = check_config(path)
    problems = system_problems(config)
    try:
        actuators = prepare_all(config)[0]
    except ConfigError as err:
        problems = err.problems + problems
    if problems:
        raise ConfigError(problems, config.source)
    return config, actuators


def config_attachment(config: Config) -> LogAttachment:
    """The config file's text as the log keeps it (`config.toml`)."""
    return LogAttachment("config.toml", (config.text or "").encode(), "application/toml")


def restart_needed(old: Config, new: Config) -> list[str]:
    """What a reload cannot change without a restart (empty: the new config can be applied)."""
    out = []
    keys = ("period_s", "socket", "log_dir", "log_queue", "log_flush_s", "experiment")
    for key in (*keys, "state_dir", "self_clearing_faults"):
        a, b = getattr(old.daemon, key), getattr(new.daemon, key)
        if a != b:
            out.append(f"daemon.{key} changed ({a} -> {b})")
    if old.daq != new.daq:
        out.append("[daq] changed")
    if old.actuator_names() != new.actuator_names():
        out.append(f"actuators changed ({old.actuator_names()} -> {new.actuator_names()})")
    # A sensor's calibration file is re-read on reload; anything else about them needs a restart.
    a = [s.model_dump(exclude={"calibration"}) for s in old.sensor]
    b = [s.model_dump(exclude={"calibration"}) for s in new.sensor]
    if a != b:
        out.append("[[sensor]] changed (other than its calibration file)")
    return out


# -- timing statistics --------------------------------------------------------------------------
