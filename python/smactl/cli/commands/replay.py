"""`smactl replay LOG.mcap`: re-run the recorded controller on the recorded inputs and say
whether every decision is reproduced bit for bit; with `--model`/`--set`, what another model or
other settings would have decided; figures as JSON, plots and a report.

Exit codes: 0 bit-exact (a what-if replay: always 0 once it ran), 1 a recorded decision not
reproduced, 2 a file that cannot be replayed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from smactl._lazy import require
from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "-" if v is None else str(v)


def write_outputs(res: Any, out_dir: Path) -> Path:
    """The recorded and the replayed run's plots (`smactl.experiments.report.run_figures`) and
    `report.md` with their figures side by side; returns the report's path."""
    from smactl.experiments.report import run_figures

    out_dir.mkdir(parents=True, exist_ok=True)
    data = res.to_json()
    lines = [f"# Replay of `{res.source}`", "", "```", res.message(), "```", ""]
    for name in res.recorded.actuators:
        rec = data["recorded"]["actuators"][name]
        rep = data["replayed"]["actuators"][name]
        lines += [f"## {name} ({rec['kind']}, against `{rec['reference']}`)", ""]
        lines += ["| figure | recorded | replayed |", "| --- | --- | --- |"]
        for key, value in rec["figures"].items():
            lines.append(f"| {key} | {_fmt(value)} | {_fmt(rep['figures'].get(key))} |")
        lines.append("")
        for label, run in (("recorded", res.recorded), ("replayed", res.replayed)):
            try:
                figs = run_figures(run, out_dir, f"{name}-{label}", name, f"{name} {label}")
            except ValueError as e:  # nothing to draw (an empty prefix)
                lines.append(f"({label}: no plots: {e})")
                continue
            lines += [f"### {label}", ""] + [f"![{f.caption}]({f.path.name})" for f in figs]
            lines.append("")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out_dir / "replay.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return path


def _replay(args: argparse.Namespace) -> int:
    if args.out:
        require("matplotlib")  # the plots, after the replay
    from smactl.replay import ReplayError, replay

    try:
        res = replay(
            args.log, model=args.model, overrides=args.set or None, progress=not args.quiet
        )
    except ReplayError as e:
        fail(str(e))
    except OSError as e:
        fail(f"{args.log}: cannot read: {e.strerror or e}")
    if args.json:
        print(json.dumps(res.to_json(), indent=1))
        print(res.message(), file=sys.stderr)
    else:
        print(res.message())
    if args.out:
        report = write_outputs(res, Path(args.out))
        print(f"report: {report}", file=sys.stderr if args.json else sys.stdout)
    return 0 if res.what_if or res.bit_exact else 1


def register(sub: Any) -> None:
    """Adds `smactl replay`."""
    p = add_command(
        sub,
        "replay",
        description="Re-runs the model and controller attached to LOG on its recorded inputs "
        "and reports whether every recorded decision (command, predicted strain, EKF update, "
        "estimated temperature) is reproduced bit for bit; the first difference names the "
        "step, the time, the field and both values. --model/--set replay the same inputs "
        "through another model or settings (open loop). Exit code 0 bit-exact, 1 a "
        "difference, 2 a log that cannot be replayed.",
    )
    p.add_argument("log", help="the MCAP log (smactl sim/demo/run)")
    p.add_argument("--model", help="another model file (JSON) instead of the attached one")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a controller setting (JSON value), e.g. --set mpc.n2=30; repeatable",
    )
    p.add_argument("--json", action="store_true", help="print the verdict and figures as JSON")
    p.add_argument("--out", help="write the plots (PNG), report.md and replay.json here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_replay)
