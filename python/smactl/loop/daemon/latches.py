"""The latched faults' state file (`STATE_DIR/latches.json`): written on every change, read at
start, so a crash, a `kill -9` or a watchdog restart after a fault starts with that actuator
still held at zero current.

A file that cannot be read or is not a latch file stops the daemon from starting (it might be
hiding a latch); its message says which file and how to go on. Written atomically (a temporary
file renamed over it), mode 0640.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

from smactl.mcaplog.private import FILE_MODE
from smactl.runner.latch import Latch

FILE_NAME = "latches.json"
FORMAT = "smactl-latches"


class LatchFileError(RuntimeError):
    """The state file exists but cannot be read as latches."""


def path_in(state_dir: Path) -> Path:
    """The state file in `state_dir`."""
    return state_dir / FILE_NAME


def load(path: Path) -> dict[str, Latch]:
    """The latches kept in `path` (none if it does not exist)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as err:
        raise LatchFileError(f"cannot read the latched faults in {path}: {err}") from err
    try:
        doc = json.loads(text)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f'not a latch file (no "format": "{FORMAT}")')
        latches = doc.get("latches")
        if not isinstance(latches, dict):
            raise ValueError('"latches" must be an object')
        return {str(name): Latch.from_dict(d) for name, d in latches.items()}
    except ValueError as err:  # JSONDecodeError included
        raise LatchFileError(
            f"{path}: {err}; it may hold a latched fault: check the wire, then fix the file or "
            "remove it to start with nothing latched"
        ) from err


def save(path: Path, latches: Mapping[str, Latch]) -> None:
    """Writes `latches` to `path` atomically (OSError to the caller)."""
    doc = {"format": FORMAT, "latches": {n: la.to_dict() for n, la in latches.items()}}
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
