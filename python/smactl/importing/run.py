"""`import_mapping`: every record of a mapping file read, brought onto the period and written
as its own log (`DIR/RECORD.mcap`). Every record is read and checked before any log is
written, so a bad record leaves no half-imported set behind."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from smactl.importing.build import ImportedRecord, build_record
from smactl.importing.errors import ImportDataError
from smactl.importing.logfile import write_log
from smactl.importing.mapping import MappingPlan, load_mapping


@dataclass(frozen=True)
class ImportResult:
    """One record imported: its log, what it holds, the messages written."""

    name: str
    path: Path
    held_out: bool
    summary: dict[str, Any]
    messages: int


def _quiet(_: str) -> None:
    pass


def import_plan(
    plan: MappingPlan,
    out_dir: str | os.PathLike[str] | None = None,
    *,
    force: bool = False,
    progress: bool = False,
    note: Callable[[str], None] = _quiet,
) -> list[ImportResult]:
    """Import every record of a checked mapping into `out_dir` (default: the mapping's `out`)."""
    out = Path(out_dir) if out_dir is not None else plan.out
    targets = {r.name: out / f"{r.name}.mcap" for r in plan.records}
    if not force:
        there = [str(p) for p in targets.values() if p.exists()]
        if there:
            raise ImportDataError(
                f"{', '.join(there)}: already there (use --force to replace, or --out DIR)"
            )
    built: list[ImportedRecord] = []
    for r in plan.records:
        started = time.perf_counter()
        rec = build_record(r, plan.period_s, progress, note)
        note(f"{r.name}: {rec.t.size} periods in {time.perf_counter() - started:.2f} s")
        built.append(rec)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for rec in built:
        path = targets[rec.plan.name]
        if force and path.exists():
            path.unlink()
        n = write_log(path, rec, plan.actuator, plan.path.resolve(), plan.text)
        results.append(ImportResult(rec.plan.name, path, rec.plan.held_out, rec.summary(), n))
    return results


def import_mapping(
    mapping: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    force: bool = False,
    progress: bool = False,
    note: Callable[[str], None] = _quiet,
) -> list[ImportResult]:
    """Load a mapping file (`ConfigError` listing its problems) and import its records
    (`ImportDataError` naming the file and what it holds)."""
    return import_plan(load_mapping(mapping), out_dir, force=force, progress=progress, note=note)
