"""The latched faults' state file (`STATE_DIR/latches.json`): written on every change, read at
start, so a crash, a `kill -9` or a watchdog restart after a fault starts with that actuator
still held at zero current.

A file that cannot be read or is not a latch file stops the daemon from starting (it might be
hiding a latch); its message says which file and how to go on. Written atomically (a temporary
file renamed over it, after an fsync), mode 0640, by `LatchWriter` on a thread of its own: the
fsync took up to 0.31 s on a shared disk, and on the loop's thread it held every other actuator's
control that long after a fault or a clear (docs/daemon.md, the soak). The output is at zero
from the fault's period whatever the file says; the file only serves the next start.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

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
    _write(path, _snapshot(latches))


def _snapshot(latches: Mapping[str, Latch]) -> dict[str, Any]:
    return {n: la.to_dict() for n, la in latches.items()}


def _write(path: Path, snapshot: dict[str, Any]) -> None:
    doc = {"format": FORMAT, "latches": snapshot}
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


class LatchWriter:
    """Saves the latches to their state file on a thread of its own, newest state first.

    `submit` (on the loop's thread) takes a copy and returns at once; a state overtaken before
    it was written is skipped, since the file only has to hold the last one. Failures come back
    through `failures` (the loop raises the event); `close` waits for the last write.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._cond = threading.Condition()
        self._pending: dict[str, Any] | None = None
        self._closed = False
        self._failures: list[str] = []
        self._thread = threading.Thread(target=self._run, name="smactl-latches", daemon=True)
        self._thread.start()

    def submit(self, latches: Mapping[str, Latch]) -> None:
        """Queue `latches` (copied now) to be written."""
        snapshot = _snapshot(latches)
        with self._cond:
            self._pending = snapshot
            self._cond.notify()

    def failures(self) -> list[str]:
        """The messages of the writes that failed since the last call."""
        with self._cond:
            out, self._failures = self._failures, []
        return out

    def close(self, timeout_s: float = 5.0) -> bool:
        """Write what is queued, then stop the thread; False if it did not finish in time."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closed:
                    self._cond.wait()
                snapshot, self._pending = self._pending, None
                if snapshot is None:
                    return
            try:
                _write(self.path, snapshot)
            except OSError as err:
                with self._cond:
                    self._failures.append(f"cannot save the latched faults to {self.path}: {err}")
