"""`smactl export LOG... --parquet DIR`: logs as Parquet tables, one per topic, every log's rows
in each with a `run` column (smactl.export; pyarrow from the `parquet` extra)."""

from __future__ import annotations

import argparse
from typing import Any

from smactl.cli.commands import add_command
from smactl.cli.commands.common import ExitCode, fail

_EPILOG = """\
Example: every run in a folder, then DuckDB over them:
  smactl export runs/ --parquet tables
  duckdb -c "SELECT run, sqrt(avg((strain - setpoint)^2)) AS rms FROM
             'tables/sma.wire1.state.parquet' WHERE setpoint IS NOT NULL GROUP BY run"
"""


def _export(args: argparse.Namespace) -> int:
    from smactl.export import ExportError, export_parquet

    try:
        result = export_parquet(args.logs, args.parquet, force=args.force)
    except ExportError as err:
        fail(str(err), ExitCode.USAGE if err.usage else ExitCode.FAILED)
    for path in result.incomplete:
        print(f"{path}: cut short (a killed run?): exported up to where it was cut")
    for path, rows in result.tables.values():
        print(f"{path}: {rows} rows")
    print(f"{len(result.logs)} log(s), {len(result.tables)} table(s) in {args.parquet}")
    return 0


def register(sub: Any) -> None:
    """Adds `export`."""
    p = add_command(
        sub,
        "export",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Export smactl logs (daemon, sim, demo, identification, imported) as "
        "Parquet tables for DuckDB, Polars or pandas: one table per topic (/sma/wire1/state -> "
        "sma.wire1.state.parquet) holding the rows of every log given, with a `run` column "
        "naming the log and `log_time_ns`, and runs.parquet with one row per log (path, "
        "complete, messages, metadata). A log cut short by a killed run is exported up to "
        "where it was cut. Needs pyarrow: pip install 'smactl[parquet]'.",
        epilog=_EPILOG,
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="MCAP logs, or folders of them")
    p.add_argument(
        "--parquet", required=True, metavar="DIR", help="folder for the tables (made if missing)"
    )
    p.add_argument("--force", action="store_true", help="overwrite tables already in DIR")
    p.set_defaults(func=_export)
