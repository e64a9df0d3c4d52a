"""The sensor calibration file: versioned JSON, validated on load with the key, the value and the
reason in every error.

```json
{
  "format": "smactl-sensor-calibration",
  "version": 1,
  "sensor": "shaft",
  "bridges": [4 x {"excitation_v": 5.0, "r1_over_r2": 1.0, "amp_gain": 176.0,
                   "gauge_factor": 3.56}],
  "t": [[4 floats], [4 floats]],
  "offsets": [4 floats],
  "drift": null | {"tau_s": [2], "gains_v": [[2] x 4], "state_at_offsets": [2]},
  "sections": null | {"ei_n_m2": ..., "radius_m": ..., "l_y_m": ...},
  "fit": {...},
  "provenance": {...}
}
```

`t` and `offsets` are (3.11): `[Fx, Fy] = T (V - offsets)`, bridges ordered `[x1, x2, y1, y2]`.
`drift` is the warm-up model (`smactl._core.DriftModel`) and the thermal state in which the
offsets were taken. `fit` holds the fit's statistics and `provenance` where it came from; both
are free-form objects.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smactl import _core

FORMAT = "smactl-sensor-calibration"
VERSION = 1

Array = NDArray[np.float64]

_BRIDGE_KEYS = ("excitation_v", "r1_over_r2", "amp_gain", "gauge_factor")
_TOP_KEYS = {
    "format",
    "version",
    "sensor",
    "bridges",
    "t",
    "offsets",
    "drift",
    "sections",
    "fit",
    "provenance",
}


class CalibrationFileError(ValueError):
    """A calibration file is malformed; the message names the file, the key and the value."""


@dataclass
class DriftSpec:
    """The warm-up drift model and the thermal state at which the offsets were taken."""

    tau_s: tuple[float, float]
    gains_v: Array
    state_at_offsets: tuple[float, float] = (0.0, 0.0)

    def model(self) -> _core.DriftModel:
        """The core's drift model."""
        return _core.DriftModel(list(self.tau_s), self.gains_v)


@dataclass
class CalibrationFile:
    """A sensor channel's calibration: the bridges, T, the offsets, optionally the drift model
    and the shaft's sections, and the fit's statistics and provenance."""

    sensor: str
    bridges: list[_core.BridgeParams]
    t: Array
    offsets: Array
    drift: DriftSpec | None = None
    sections: dict[str, float] | None = None
    fit: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def calibration(self) -> _core.Calibration:
        """The core's `Calibration` (T and offsets)."""
        return _core.Calibration(self.t, self.offsets)

    def chain(self, state: tuple[float, float] | None = None) -> _core.SensorChain:
        """A per-sample chain; `state` is the thermal state now (default: as at the offsets)."""
        drift = self.drift.model() if self.drift else None
        at = self.drift.state_at_offsets if self.drift else (0.0, 0.0)
        return _core.SensorChain(self.bridges, self.calibration(), drift, at, state or at)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "sensor": self.sensor,
            "bridges": [{k: getattr(b, k) for k in _BRIDGE_KEYS} for b in self.bridges],
            "t": np.asarray(self.t).tolist(),
            "offsets": np.asarray(self.offsets).tolist(),
            "drift": None
            if self.drift is None
            else {
                "tau_s": list(self.drift.tau_s),
                "gains_v": np.asarray(self.drift.gains_v).tolist(),
                "state_at_offsets": list(self.drift.state_at_offsets),
            },
            "sections": self.sections,
            "fit": jsonable(self.fit),
            "provenance": jsonable(self.provenance),
        }

    def to_json(self) -> str:
        """The file's text; the same checks as on load (CalibrationFileError)."""
        d = self.to_dict()
        parse_calibration(d, f"calibration of {self.sensor!r}")
        return json.dumps(d, indent=2, allow_nan=False) + "\n"

    def save(self, path: str | Path) -> None:
        """Writes the file (atomically: a temporary file renamed over it)."""
        path = Path(path)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(self.to_json())
        tmp.replace(path)


def jsonable(x: Any, nonfinite_to_none: bool = True) -> Any:
    """Arrays and numpy scalars to plain lists and numbers, keys to strings, recursively; with
    `nonfinite_to_none`, nan and inf to None (strict JSON), else kept (`allow_nan` output)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v, nonfinite_to_none) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v, nonfinite_to_none) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), nonfinite_to_none)
    if isinstance(x, np.generic):
        return jsonable(x.item(), nonfinite_to_none)
    if nonfinite_to_none and isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _fail(where: str, key: str, value: Any, reason: str) -> CalibrationFileError:
    numeric = isinstance(value, float | int) and not isinstance(value, bool)
    shown = repr(value) if numeric else json.dumps(value)
    if len(shown) > 80:
        shown = shown[:77] + "..."
    return CalibrationFileError(f"{where}: {key} = {shown}: {reason}")


def _number(where: str, key: str, v: Any, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _fail(where, key, v, "must be a number")
    if not math.isfinite(v):
        raise _fail(where, key, v, "must be finite")
    if positive and v <= 0:
        raise _fail(where, key, v, "must be > 0")
    return float(v)


def _vector(where: str, key: str, v: Any, n: int) -> list[float]:
    if not isinstance(v, list) or len(v) != n:
        raise _fail(where, key, v, f"must be a list of {n} numbers")
    return [_number(where, f"{key}[{i}]", x) for i, x in enumerate(v)]


def _matrix(where: str, key: str, v: Any, rows: int, cols: int) -> Array:
    if not isinstance(v, list) or len(v) != rows:
        raise _fail(where, key, v, f"must be {rows} rows of {cols} numbers")
    return np.array([_vector(where, f"{key}[{i}]", r, cols) for i, r in enumerate(v)])


def _keys(where: str, key: str, obj: Any, allowed: set[str], required: set[str]) -> None:
    if not isinstance(obj, dict):
        raise _fail(where, key, obj, "must be an object")
    for k in obj:
        if k not in allowed:
            raise _fail(where, f"{key}.{k}" if key else k, obj[k], "unknown key")
    for k in sorted(required - set(obj)):
        raise CalibrationFileError(f"{where}: {key + '.' if key else ''}{k}: missing")


def parse_calibration(obj: Any, where: str = "calibration") -> CalibrationFile:
    """Validates a parsed JSON object; every error names `where`, the key and the value."""
    # Format and version first: another version may have other keys.
    _keys(where, "", obj, set(obj) if isinstance(obj, dict) else set(), {"format", "version"})
    if obj["format"] != FORMAT:
        raise _fail(where, "format", obj["format"], f"must be {FORMAT!r}")
    if obj["version"] != VERSION:
        raise _fail(where, "version", obj["version"], f"unsupported (this smactl reads {VERSION})")
    _keys(where, "", obj, _TOP_KEYS, {"format", "version", "sensor", "bridges", "t", "offsets"})
    sensor = obj["sensor"]
    if not isinstance(sensor, str) or not sensor or "/" in sensor:
        raise _fail(where, "sensor", sensor, "must be a non-empty name without '/'")
    bl = obj["bridges"]
    if not isinstance(bl, list) or len(bl) != 4:
        raise _fail(where, "bridges", bl, "must be a list of 4 bridges [x1, x2, y1, y2]")
    bridges = []
    for i, b in enumerate(bl):
        key = f"bridges[{i}]"
        _keys(where, key, b, set(_BRIDGE_KEYS), set(_BRIDGE_KEYS))
        vals = [_number(where, f"{key}.{k}", b[k], positive=True) for k in _BRIDGE_KEYS]
        bridges.append(_core.BridgeParams(*vals))
    t = _matrix(where, "t", obj["t"], 2, 4)
    offsets = np.array(_vector(where, "offsets", obj["offsets"], 4))
    drift = None
    d = obj.get("drift")
    if d is not None:
        _keys(where, "drift", d, {"tau_s", "gains_v", "state_at_offsets"}, {"tau_s", "gains_v"})
        tau = _vector(where, "drift.tau_s", d["tau_s"], 2)
        for i, v in enumerate(tau):
            if v <= 0:
                raise _fail(where, f"drift.tau_s[{i}]", v, "must be > 0")
        gains = _matrix(where, "drift.gains_v", d["gains_v"], 4, 2)
        at = _vector(where, "drift.state_at_offsets", d.get("state_at_offsets", [0, 0]), 2)
        drift = DriftSpec((tau[0], tau[1]), gains, (at[0], at[1]))
    sections = obj.get("sections")
    if sections is not None:
        keys = {"ei_n_m2", "radius_m", "l_y_m"}
        _keys(where, "sections", sections, keys, keys)
        sections = {
            k: _number(where, f"sections.{k}", sections[k], positive=True) for k in sorted(keys)
        }
    for k in ("fit", "provenance"):
        if k in obj and not isinstance(obj[k], dict):
            raise _fail(where, k, obj[k], "must be an object")
    return CalibrationFile(
        sensor,
        bridges,
        t,
        offsets,
        drift,
        sections,
        dict(obj.get("fit", {})),
        dict(obj.get("provenance", {})),
    )


def loads_calibration(text: str, where: str = "calibration") -> CalibrationFile:
    """Parses and validates a calibration file's text."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise CalibrationFileError(f"{where}: not JSON: {e}") from e
    return parse_calibration(obj, where)


def load_calibration(path: str | Path) -> CalibrationFile:
    """Reads and validates a calibration file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise CalibrationFileError(f"{path}: cannot read: {e.strerror}") from e
    return loads_calibration(text, str(path))
