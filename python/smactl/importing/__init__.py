"""`smactl import` (SPEC section 4): recordings of a bench that already exists (CSV/TSV, MATLAB
`.mat` v5 and v7.3, Parquet, other tools' MCAP) brought in through a small TOML mapping file
and written as smactl's own logs, one per record, which `smactl.runlog` and `read_log` read as
any run's. docs/bench.md explains the mapping file key by key.

- `errors`: `ImportDataError`, every refusal of a recording.
- `units`: the units a mapping may name and their factors to SI.
- `mapping`: the mapping file's schema (pydantic, every problem with its key) and its records
  (`load_mapping`, `MappingPlan`, `RecordPlan`).
- `sources`: one reader per format; names in, numbers out.
- `resample`: channels onto the control period (the input averaged over the period it was
  applied, the output interpolated; gaps and NaNs marked, never interpolated over).
- `build`: one record from its files to per-period values (`ImportedRecord`).
- `logfile`: an imported record as an MCAP log (topics, schema, metadata, attachments).
- `run`: a whole mapping imported (`import_mapping`).

Each imports only the ones listed before it (`sources`, `resample` and `mapping` not each
other): the importing contract of pyproject's `[tool.importlinter]`. May import:
`smactl.mcaplog`, `smactl.config` (its problems and TOML parser), NumPy, scipy, and h5py or
pyarrow only when a file needs them. The command line is `smactl.cli.commands.import_data`.
"""

from smactl.importing.build import ImportedRecord, build_record, strain_map
from smactl.importing.errors import ImportDataError
from smactl.importing.logfile import (
    ATTACHMENT,
    ATTACHMENT_FORMAT,
    ATTACHMENT_VERSION,
    BACKEND,
    EXPERIMENT,
    MAPPING_ATTACHMENT,
    STATE_SCHEMA,
)
from smactl.importing.mapping import MappingPlan, RecordPlan, load_mapping, validate_mapping
from smactl.importing.resample import Series, interpolate, period_average
from smactl.importing.run import ImportResult, import_mapping, import_plan

__all__ = [
    "ATTACHMENT",
    "ATTACHMENT_FORMAT",
    "ATTACHMENT_VERSION",
    "BACKEND",
    "EXPERIMENT",
    "MAPPING_ATTACHMENT",
    "STATE_SCHEMA",
    "ImportDataError",
    "ImportResult",
    "ImportedRecord",
    "MappingPlan",
    "RecordPlan",
    "Series",
    "build_record",
    "import_mapping",
    "import_plan",
    "interpolate",
    "load_mapping",
    "period_average",
    "strain_map",
    "validate_mapping",
]
