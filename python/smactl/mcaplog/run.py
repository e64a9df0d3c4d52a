"""What identifies a run's log: its file name, its `run` metadata record, and the files embedded
in it (config, model and calibration files)."""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from smactl.mcaplog.private import make_dirs


def smactl_version() -> str:
    """The installed smactl version."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("smactl")
    except PackageNotFoundError:
        return "0+unknown"


def run_metadata(backend: str, experiment: str | None = None, **extra: Any) -> dict[str, str]:
    """The `run` metadata record: smactl version, backend, experiment (if any), host, plus
    `extra` (stringified; None values left out)."""
    out = {"smactl_version": smactl_version(), "backend": backend, "host": socket.gethostname()}
    if experiment:
        out["experiment"] = experiment
    out.update({k: str(v) for k, v in extra.items() if v is not None})
    return out


def run_log_path(log_dir: str | os.PathLike[str], prefix: str = "smactl") -> Path:
    """A new, unused file name `PREFIX-YYYYmmddTHHMMSSZ.mcap` (with `-N` if taken) in
    `log_dir` (created if missing, mode 0750: `private.make_dirs`)."""
    d = Path(log_dir)
    make_dirs(d)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    path = d / f"{prefix}-{stamp}.mcap"
    n = 1
    while path.exists():
        path = d / f"{prefix}-{stamp}-{n}.mcap"
        n += 1
    return path


@dataclass(frozen=True, slots=True)
class LogAttachment:
    """A file to embed in the log (the config, a model file)."""

    name: str
    data: bytes
    media_type: str = "application/octet-stream"
