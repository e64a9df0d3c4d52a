"""Resolve a `[daq] backend` name to a class, check it, and build the backend.

Names: `sim`, `can` and `replay` are smactl's own backends (imported lazily, so a missing optional
part only matters when it is asked for); anything else is `module:Class` (or
`package.module:Outer.Inner`), imported with importlib. The class must implement
`smactl.daq.base.DaqBackend`: methods `open`, `read`, `command`, `advance`, `close` and a bool
attribute `hardware` (on the class or set by `__init__`).

Construction: `cls(**options)` with the `[daq.options]` table. A backend may declare a pydantic
model `Options` (a class attribute); the options are then validated with it first, so that
`smactl config check` names the bad key (`daq.options.channel`). See docs/plugins.md.
"""

from __future__ import annotations

import importlib
import inspect
import os
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from smactl._lazy import missing_extra
from smactl.config.load import load_config
from smactl.config.problems import ConfigError, Problem, from_validation
from smactl.config.schema import Config
from smactl.daq.base import DaqBackend

#: smactl's own backends, by name.
BUILTIN: dict[str, str] = {
    "sim": "smactl.daq.sim:SimBackend",
    "can": "smactl.daq.can:CanBackend",
    "replay": "smactl.daq.replay:ReplayBackend",
    "fault": "smactl.daq.fault:FaultBackend",
    "camera": "smactl.daq.camera:CameraBackend",
}
#: What `DaqBackend` requires, with the number of positional arguments each method takes
#: (besides self) when called by the daemon.
REQUIRED_METHODS: dict[str, int] = {"open": 2, "read": 0, "command": 1, "advance": 1, "close": 0}


class PluginError(RuntimeError):
    """A backend name that cannot be resolved, a class that is not a `DaqBackend`, or options
    it refuses; the message says which step failed and why."""


def _target(name: str) -> str:
    if name in BUILTIN:
        return BUILTIN[name]
    if ":" not in name:
        raise PluginError(
            f"unknown backend {name!r}: use one of {', '.join(BUILTIN)} or 'module:Class'"
        )
    return name


def resolve_backend(name: str) -> type:
    """The backend class named `name` (see the module doc), checked against `DaqBackend`."""
    target = _target(name)
    module_name, _, qualname = target.partition(":")
    if not module_name or not qualname:
        raise PluginError(f"backend {name!r}: expected 'module:Class'")
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # any import-time failure of user code is reported, not raised
        what = f"built-in backend {name!r} is not available" if name in BUILTIN else name
        hint = missing_extra(err) if isinstance(err, ImportError) else None
        raise PluginError(
            f"{what}: cannot import module {module_name!r}: {type(err).__name__}: {err}"
            + (f" ({hint})" if hint else "")
        ) from err
    obj: Any = module
    for part in qualname.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError as err:
            raise PluginError(
                f"backend {name!r}: module {module_name!r} has no attribute {qualname!r}"
            ) from err
    if not inspect.isclass(obj):
        raise PluginError(f"backend {name!r}: {target} is a {type(obj).__name__}, not a class")
    check_backend_class(obj, name)
    return obj


def check_backend_class(cls: type, name: str | None = None) -> None:
    """Raise `PluginError` unless `cls` has every `DaqBackend` method, callable with the
    arguments the daemon passes."""
    label = name or f"{cls.__module__}:{cls.__qualname__}"
    missing = [m for m in REQUIRED_METHODS if not callable(getattr(cls, m, None))]
    if missing:
        raise PluginError(
            f"backend {label!r} does not implement DaqBackend: missing method(s) "
            f"{', '.join(missing)}"
        )
    for method, nargs in REQUIRED_METHODS.items():
        try:
            sig = inspect.signature(getattr(cls, method))
        except (TypeError, ValueError):  # builtins without a signature: trust them
            continue
        params = list(sig.parameters.values())
        if params and params[0].name in ("self", "cls"):
            params = params[1:]
        positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
        varargs = any(p.kind == p.VAR_POSITIONAL for p in params)
        required = [p for p in positional if p.default is p.empty]
        if len(required) > nargs or (len(positional) < nargs and not varargs):
            raise PluginError(
                f"backend {label!r}: {method}{sig} does not accept the {nargs} argument(s) "
                "DaqBackend passes"
            )


def options_model(cls: type) -> type[BaseModel] | None:
    """The backend's `Options` pydantic model, if it declares one."""
    model = getattr(cls, "Options", None)
    if inspect.isclass(model) and issubclass(model, BaseModel):
        return model
    return None


def validate_options(cls: type, options: Mapping[str, Any]) -> list[Problem]:
    """Problems with `[daq.options]` for `cls` (empty if fine or if `cls` declares no model)."""
    model = options_model(cls)
    if model is None:
        return []
    try:
        model.model_validate(dict(options))
    except ValidationError as err:
        return from_validation(err, "daq.options", model)
    return []


def create_backend(name: str, options: Mapping[str, Any] | None = None) -> DaqBackend:
    """Resolve `name`, build it with `options` and check the instance (`hardware` a bool)."""
    cls = resolve_backend(name)
    options = dict(options or {})
    problems = validate_options(cls, options)
    if problems:
        raise PluginError(
            f"backend {name!r}: invalid options: " + "; ".join(str(p) for p in problems)
        )
    try:
        backend = cls(**options)
    except Exception as err:
        raise PluginError(
            f"backend {name!r}: {cls.__qualname__}(**{options!r}) failed: "
            f"{type(err).__name__}: {err}"
        ) from err
    hardware = getattr(backend, "hardware", None)
    if not isinstance(hardware, bool):
        raise PluginError(
            f"backend {name!r}: attribute 'hardware' must be a bool (True: wall clock, False: "
            f"simulated time), got {hardware!r}"
        )
    if not isinstance(backend, DaqBackend):  # belt and braces: the runtime Protocol check
        raise PluginError(f"backend {name!r}: instance does not implement DaqBackend")
    return backend


def check_config(path: str | os.PathLike[str], env: Mapping[str, str] | None = None) -> Config:
    """`smactl config check FILE`, its part about the file and the backend: everything
    `load_config` checks, and also that the backend resolves (its module imports, its class
    implements `DaqBackend`) and, when the backend declares an `Options` model, that
    `[daq.options]` is valid for it."""
    config = load_config(path, env)
    try:
        cls = resolve_backend(config.daq.backend)
    except PluginError as err:
        raise ConfigError([Problem("daq.backend", config.daq.backend, str(err))], path) from err
    problems = validate_options(cls, config.daq.options)
    if problems:
        raise ConfigError(problems, path)
    return config


def check_report(path: str | os.PathLike[str]) -> tuple[int, str]:
    """What `check_config` says of FILE as one text, and its exit code (0 valid, 1 not)."""
    try:
        config = check_config(path)
    except ConfigError as err:
        return 1, str(err)
    names = ", ".join(config.actuator_names()) or "none"
    sensors = ", ".join(config.sensor_names()) or "none"
    return 0, (
        f"{path}: ok (backend {config.daq.backend}, period {config.daemon.period_s} s, "
        f"actuators: {names}; sensors: {sensors})"
    )
