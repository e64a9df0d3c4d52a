"""`smactl predict MODEL LOG`: runs MODEL over the recorded input of LOG (a smactl run,
identification or imported log): the open-loop model, the adaptive model's one-step prediction
with its output correction and its N-step prediction (N: the MPC's horizon), beside the
persistence predictor (next = last measured); prints RMS and max errors (in the sensor's unit
too where the log gives it), writes a log and a plot (docs/mpc.md, "Predicting a record")."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from smactl._lazy import require
from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail


def _predict(args: argparse.Namespace) -> int:
    if not args.no_plot:
        require("matplotlib")
    from smactl.experiments.plots import predictions
    from smactl.model import ModelError, load_model
    from smactl.model.predict import PredictError, predict, summary, write_log

    try:
        model = load_model(args.model)
    except ModelError as e:
        fail(str(e))
    if args.horizon is not None and args.horizon < 1:
        fail(f"--horizon {args.horizon}: must be at least 1 period")
    out = Path(args.out) if args.out else Path(args.log).with_suffix(".predict.mcap")
    if out.exists() and not args.force:
        fail(f"{out}: exists (use --force to overwrite, or --out)")
    try:
        p = predict(model, args.log, args.actuator, args.settings, args.horizon)
        if out.exists():
            out.unlink()
        write_log(p, model, out)
    except PredictError as e:
        fail(str(e))
    except OSError as e:
        fail(f"{out}: cannot write: {e.strerror or e}")
    print(summary(p))
    print(f"log: {out}")
    if not args.no_plot:
        png = out.with_suffix(".png")
        series = {
            "open-loop model": p.series["open_loop"],
            "adaptive, one step": p.series["one_step"],
            f"adaptive, {p.n} steps": p.series["n_step"],
            "persistence": p.series["persistence"],
        }
        ref = p.reference if p.reference_key == "strain_true" else None
        predictions(
            p.t,
            p.strain,
            series,
            p.command_a,
            out=png,
            reference=ref,
            title=f"{Path(p.source).name}: {p.actuator}",
            input_kind=model.thermal.input,
        )
        print(f"plot: {png}")
    if args.json:
        Path(args.json).write_text(json.dumps(p.figures(), indent=1) + "\n", encoding="utf-8")
    return 0


#: The command's options: flags and their argparse keywords.
OPTIONS: tuple[tuple[tuple[str, ...], dict[str, Any]], ...] = (
    (("model",), {"help": "model file (from `smactl identify` or `smactl fit`)"}),
    (("log",), {"help": "a smactl MCAP log with /sma/ID/state"}),
    (("--actuator",), {"help": "the actuator (default: the log's only one)"}),
    (("--out",), {"help": "output log (default: LOG with .predict.mcap; a PNG beside it)"}),
    (("--force",), {"action": "store_true", "help": "overwrite the output log"}),
    (
        ("--settings",),
        {
            "help": "controller settings as a JSON patch over the default preset and "
            'predict\'s own (correction.mode = "trend", correction.lost_window = 300), e.g. '
            '\'{"correction": {"mode": "bias"}}\''
        },
    ),
    (("--horizon",), {"type": int, "help": "N of the N-step prediction (default: mpc.n2)"}),
    (("--no-plot",), {"action": "store_true", "help": "no PNG"}),
    (("--json",), {"help": "write the figures to this JSON file"}),
)


def register(sub: Any) -> None:
    """Adds `smactl predict`."""
    p = add_command(
        sub,
        "predict",
        description=__doc__.split("\n\n")[0].replace("\n", " "),
    )
    for flags, kwargs in OPTIONS:
        p.add_argument(*flags, **kwargs)
    p.set_defaults(func=_predict)
