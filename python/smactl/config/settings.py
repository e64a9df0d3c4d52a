"""Controller settings (MPC, EKF, PID and the rest of the core's `ControllerSettings`): the one
path from defaults to the settings a controller runs with.

The layers, each over the one before, key by key (a table merges into a table, anything else
replaces): the core's preset (`"default"` or `"thesis"`) <- a settings file (a run's
`controller.json`) <- the config (`[actuator]` limits and its `[actuator.mpc/ekf/pid/correction]`
tables, `actuator_patch`) <- the command line (`smactl sim --settings`, `smactl replay --set`).
The core merges the result over the preset and checks it, naming the bad key
(`_core.SmactlError`); `resolve` is the only call of `smactl._core.controller_settings` with a
patch in the package.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from smactl import _core
from smactl.config.schema import ActuatorConfig

#: A layer: a settings patch as a table or its JSON text; None (or empty) adds nothing.
Patch = Mapping[str, Any] | str | None


def merge(base: Any, patch: Any) -> Any:
    """`patch` over `base` as the core merges settings: tables key by key, recursively; any
    other value replaces."""
    if isinstance(base, Mapping) and isinstance(patch, Mapping):
        out = dict(base)
        for k, v in patch.items():
            out[k] = merge(base.get(k), v) if k in base else v
        return out
    return patch


def _table(layer: Mapping[str, Any] | str) -> Mapping[str, Any]:
    if not isinstance(layer, str):
        return layer
    table = json.loads(layer)
    if not isinstance(table, dict):
        raise ValueError(f"controller settings: expected a JSON object, got {layer!r}")
    return table


def merged_patch(*layers: Patch) -> str | None:
    """The layers (lowest first) as one patch, JSON text; None if they add nothing. A single
    layer given as text goes to the core as it is, so the core's own error names its fault;
    text layers merged with others must be JSON objects (`ValueError` otherwise), an empty one
    adding nothing."""
    given = [layer for layer in layers if isinstance(layer, str) or layer]
    if not given:
        return None
    if len(given) == 1 and isinstance(given[0], str):
        return given[0]
    out: Mapping[str, Any] = {}
    for layer in given:
        if layer:
            out = merge(out, _table(layer))
    return json.dumps(out)


def resolve(preset: str = "default", *layers: Patch) -> str:
    """The whole settings (JSON) of `preset` with the layers over it (lowest first: defaults,
    file, config, command line), as the core checks them; `_core.SmactlError` names a key it
    refuses."""
    return _core.controller_settings(preset, merged_patch(*layers))


def resume_temperature(act: ActuatorConfig, ambient_c: float) -> float:
    """Where the thermal cut of `act` on its estimate (`estimate_limit_c`, L) releases:
    `max(L - 20, (L + ambient) / 2)`, just below the limit at most."""
    limit = act.estimate_limit_c()
    resume = max(limit - 20.0, 0.5 * (limit + ambient_c))
    return min(resume, limit - 1e-3)


def actuator_patch(
    act: ActuatorConfig, period_s: float, ambient_c: float
) -> tuple[str, dict[str, Any]]:
    """(preset, patch) of one actuator's config: the limits from its table and the period, its
    `[actuator.mpc/ekf/pid/correction]` tables, and the two keys of smactl's own (`mpc.preset`
    picks the preset, `ekf.enabled` the adaptation). `_core.SmactlError` naming the key for a
    bad one."""
    mpc = dict(act.mpc)
    ekf = dict(act.ekf)
    preset = mpc.pop("preset", "default")
    if not isinstance(preset, str):
        raise _core.SmactlError(f"mpc.preset: must be a string, got {preset!r}")
    patch: dict[str, Any] = {
        # The core's u_min_a / u_max_a are in the input's own unit (A for current).
        "u_min_a": act.limits()[0],
        "u_max_a": act.limits()[1],
        "ts": period_s,
        "temperature_limit_c": act.estimate_limit_c(),
        "temperature_resume_c": resume_temperature(act, ambient_c),
    }
    if "enabled" in ekf:
        enabled = ekf.pop("enabled")
        if not isinstance(enabled, bool):
            raise _core.SmactlError(f"ekf.enabled: must be a boolean, got {enabled!r}")
        patch["adapt"] = enabled
    if mpc:
        patch["mpc"] = mpc
    if ekf:
        patch["ekf"] = ekf
    if act.pid:
        patch["pid"] = dict(act.pid)
    if act.correction:
        patch["correction"] = dict(act.correction)
    if not act.latency_compensation:  # (the default left out: the settings as before it)
        patch["latency_compensation"] = False
    return preset, patch


def controller_settings(act: ActuatorConfig, period_s: float, ambient_c: float) -> tuple[str, str]:
    """(preset, settings JSON) of one actuator, its config over the preset (`actuator_patch`,
    `resolve`). Raises `_core.SmactlError` naming the key."""
    preset, patch = actuator_patch(act, period_s, ambient_c)
    return preset, resolve(preset, patch)
