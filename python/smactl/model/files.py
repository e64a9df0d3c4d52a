"""Model files (SPEC section 4): load, validate, save.

The schema and its validation live in the Rust core (`smactl._core.Model`), so the daemon, the
CLI and the tests all read a file the same way; this module adds the file I/O and the errors that
name the file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from smactl import _core

FORMAT = "smactl-model"
VERSION: int = _core.MODEL_VERSION


class ModelError(ValueError):
    """A model file that cannot be read or does not validate; the message names file and field."""


def load_model(path: str | os.PathLike[str]) -> _core.Model:
    """Reads and validates a model file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise ModelError(f"{p}: cannot read model file: {e.strerror or e}") from e
    except UnicodeDecodeError:  # its message would quote a byte of the file
        raise ModelError(f"{p}: cannot read model file: not UTF-8 text") from None
    return parse_model(text, source=str(p))


def parse_model(text: str, source: str = "<model>") -> _core.Model:
    """Validates model-file JSON text."""
    try:
        return _core.Model.from_json(text)
    except _core.SmactlError as e:
        raise ModelError(f"{source}: {e}") from e


def build_model(
    thermal: _core.ThermalParams,
    foa: list[dict[str, Any]],
    fod: list[dict[str, Any]],
    provenance: dict[str, Any],
    reversal_eps_c: float = 0.0,
) -> _core.Model:
    """A validated model from its parts; each curve is `{level_c, weights, rms, samples}` (plus
    optionally `level_current_a`)."""
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "thermal": json.loads(thermal.to_json()),
        "foa": {"curves": foa},
        "fod": {"curves": fod},
        "reversal_eps_c": reversal_eps_c,
        "provenance": provenance,
    }
    return parse_model(json.dumps(doc, allow_nan=False), source="identified model")


def with_input(text: str, kind: str, supply_v: float | None, source: str = "<model>") -> str:
    """Model-file JSON `text` with its thermal input (`thermal.input`) replaced by `kind`
    (current, voltage, pwm, power) and, for pwm, `supply_v` (None: the file's own); the same
    text when nothing changes. The hysteresis is in temperature, so one identified wire can be
    driven by any driver. `ModelError` names the file for a drive the core refuses."""
    model = parse_model(text, source)
    supply = model.thermal.supply_v if supply_v is None else supply_v
    if (kind, supply if kind == "pwm" else 0.0) == (model.thermal.input, model.thermal.supply_v):
        return text
    try:
        thermal = model.thermal.with_input(kind, supply)
    except _core.SmactlError as e:
        raise ModelError(f"{source}: {e}") from e
    doc = json.loads(text)
    doc["thermal"] = json.loads(thermal.to_json())
    return json.dumps(doc, indent=2, allow_nan=False)


def identified_range(model: _core.Model) -> tuple[float, float] | None:
    """The current range the model was identified over (`provenance.identify`), A, or None
    (a model without that record): outside it the curves are extrapolated."""
    ident = json.loads(model.to_json()).get("provenance", {}).get("identify", {})
    lo, hi = ident.get("i_min_a"), ident.get("i_max_a")
    ok = all(isinstance(v, int | float) and math.isfinite(v) for v in (lo, hi))
    return (float(lo), float(hi)) if ok and lo < hi else None


def save_model(model: _core.Model, path: str | os.PathLike[str]) -> Path:
    """Writes a model file atomically (temporary file, fsync, rename): a crash never leaves a
    half-written model behind."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(model.to_json())
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
