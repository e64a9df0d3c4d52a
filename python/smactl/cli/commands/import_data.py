"""`smactl import MAPPING.toml`: a bench's recordings (CSV/TSV, MATLAB .mat, Parquet, other
tools' MCAP) brought in through a mapping file and written as smactl's own logs, one per
record (`smactl.importing`; docs/bench.md).

Exit codes: 0 imported (or checked), 2 a mapping or a recording that cannot be imported.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail

EXAMPLE = """\
example mapping (bench.toml): a PWM driver logged at 1 kHz, a position sensor in mm at
100 Hz in a second file, on a clock 0.137 s behind:

  period_s = 0.03                 # the control period the channels are brought onto
  actuator = "wire"

  [time]
  column = "t_s"                  # the time column every channel uses unless it has its own
  unit = "s"                      # s | ms | us | ns

  [input]                         # the driver's command, in its own unit
  column = "duty"
  kind = "duty"                   # current | voltage | duty | power
  unit = "fraction"               # duty: fraction | %   (current A|mA, voltage V|mV, power W|mW)
  supply_v = 25.0                 # the supply the PWM switches

  [output]                        # strain = sign * (scale * x + offset_m) / gauge_length_m
  column = "position_mm"
  time = "t_ms"                   # its own time column...
  time_unit = "ms"                # ...in ms
  clock_offset_s = 0.137          # added to its times: its logger's clock started later
  quantity = "position"           # strain | position | voltage (a sensor's, with scale in m/V)
  unit = "mm"                     # position: m | mm | um
  sign = -1                       # a longer wire must give a larger strain
  gauge_length_m = 1.0
  zero = "first"                  # re-zero each record: none | first | window (zero_window_s)
  zero_strain = 0.04              # ...to this strain

  [[record]]
  name = "major-loop"
  file = "loop_driver.csv"
  [record.output]                 # any key of a channel table, for this record only
  file = "loop_position.csv"

  [[record]]
  name = "steps"
  file = "steps.mat"              # a MAT file: column is the variable (struct.field, data(:,2))
  held_out = true                 # kept out of fitting
  window_s = [10.0, 70.0]         # only this span of the file (its own time axis, s)

Each record becomes DIR/NAME.mcap: the per-period state on /sma/ACTUATOR/state (strain, valid,
the input in its own SI unit as `input`, current/voltage/temperature where logged), gaps as
import_gap events, the run metadata (input kind and unit, source, held_out) and the mapping
attached. docs/bench.md explains every key."""


def _fmt(v: Any, spec: str = ".4g") -> str:
    return "-" if v is None else format(v, spec)


def _table(rows: list[dict[str, Any]]) -> str:
    head = ("record", "held out", "periods", "valid", "input", "strain", "log")
    lines = [head]
    for r in rows:
        s = r["summary"]
        lines.append(
            (
                r["name"],
                "yes" if r["held_out"] else "no",
                f"{s['periods']} ({s['duration_s']:.1f} s)",
                f"{100.0 * s['valid'] / max(1, s['periods']):.1f} %",
                f"{_fmt(s['input_min'])} .. {_fmt(s['input_max'])}",
                f"{_fmt(s['strain_min'])} .. {_fmt(s['strain_max'])}",
                str(r["path"] or "-"),
            )
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in lines
    )


def _import(args: argparse.Namespace) -> int:
    from smactl.config import ConfigError
    from smactl.importing import ImportDataError, build_record, import_plan, load_mapping

    quiet = args.quiet or args.json

    def note(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr)

    started = time.perf_counter()
    try:
        plan = load_mapping(args.mapping)
        if args.check:
            rows = []
            for r in plan.records:
                rec = build_record(r, plan.period_s, not quiet, note)
                rows.append(
                    {"name": r.name, "held_out": r.held_out, "summary": rec.summary(), "path": None}
                )
        else:
            results = import_plan(plan, args.out, force=args.force, progress=not quiet, note=note)
            rows = [
                {"name": r.name, "held_out": r.held_out, "summary": r.summary, "path": r.path}
                for r in results
            ]
    except ConfigError as e:
        fail(f"{args.mapping}: {e}")
    except ImportDataError as e:
        fail(str(e))
    except OSError as e:
        fail(f"{e.filename or args.mapping}: {e.strerror or e}")
    elapsed = time.perf_counter() - started
    if args.json:
        print(json.dumps({"records": rows, "seconds": elapsed}, indent=1, default=str))
        return 0
    print(_table(rows))
    what = "checked" if args.check else "imported"
    print(f"{len(rows)} record(s) {what} in {elapsed:.2f} s", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    """Adds `smactl import`."""
    p = add_command(
        sub,
        "import",
        description="Reads the recordings a mapping file names (CSV/TSV with a header row, "
        "MATLAB .mat v5 and v7.3 (h5py: pip install 'smactl[mat73]'), Parquet (pyarrow: "
        "pip install 'smactl[parquet]'), MCAP of other tools with json messages), converts "
        "units and position to strain, re-zeroes each record, brings every channel onto the "
        "control period (the input averaged over the period it was applied, the output "
        "interpolated at the period's time; gaps and NaNs marked invalid, never interpolated "
        "over) and writes one smactl MCAP log per record, which smactl's log readers, the "
        "report and the fitting steps read as any run's. Every record is checked before a "
        "log is written.",
        epilog=EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("mapping", help="the mapping file (TOML; see the example below)")
    p.add_argument(
        "--out", help="folder of the logs (default: the mapping's `out`, else imported/ beside it)"
    )
    p.add_argument("--force", action="store_true", help="replace logs that are already there")
    p.add_argument(
        "--check", action="store_true", help="read and check every record, write nothing"
    )
    p.add_argument("--json", action="store_true", help="print the records' figures as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=_import)
