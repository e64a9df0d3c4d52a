"""`smactl fit`: a model file from recordings (SPEC section 4; docs/bench.md, section 2).

    smactl fit LOG.mcap --out MODEL.json [--thermal FILE.json] [--force]
    smactl fit RECORD.mcap... --out MODEL.json [--wire D L | --thermal FILE.json]
               [--shape monotone|free] [--levels N] [--keep-thermal] [--plot PNG] [--json]

One identification log (`smactl identify`'s) is refitted from the log alone
(`fit_from_log`). Any other logs, records imported by `smactl import` or runs, are fitted
from what they hold (`smactl.model.identify.fromrecords`), with what the fit found printed
(or as JSON) and, with `--plot`, drawn. Errors are one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from smactl import _core
from smactl._lazy import require
from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail
from smactl.cli.commands.identify import (
    _check_output,
    _integer,
    _number,
    _one_line,
    _print_table,
    _thermal,
)
from smactl.model.identify import (
    IdentifyError,
    curve_table,
    fit_from_log,
    is_identification_log,
    thermal_for_wire,
)
from smactl.model.identify.fromrecords import RecordsFit, RecordsFitSettings, fit_records
from smactl.model.identify.openloop import npm_predict
from smactl.model.identify.records import Recording, read_recordings
from smactl.model.identify.thermal import estimate_temperatures


def register(sub: Any) -> None:
    """Adds `fit`."""
    f = add_command(
        sub,
        "fit",
        description="One identification log (smactl identify's): rebuilds its curves and fits "
        "the model, bit for bit the live run's unless --thermal changes the temperature model. "
        "Any other logs (records imported by smactl import, runs): fits from what they hold "
        "(a major loop, steps, ramps, partial or repeated reversal curves, random input), "
        "deriving the curves the data lack from the major branches, and fits the thermal time "
        "constant from the strain (docs/bench.md, section 2). Held-out records are left out.",
    )
    f.add_argument("log", type=Path, nargs="+", help="MCAP log(s)")
    f.add_argument("--out", type=Path, required=True, help="model file to write (JSON)")
    f.add_argument("--thermal", type=Path, help="thermal parameters (JSON): refit / the prior")
    rec = f.add_argument_group("records", "fitting from any records (not an identification log)")
    rec.add_argument(
        "--wire",
        type=_number,
        nargs=2,
        metavar=("DIAMETER_M", "LENGTH_M"),
        help="the wire's diameter and length, m: the thermal prior (Table 2.1 scaled to it) "
        "when there is no --thermal",
    )
    rec.add_argument(
        "--resistance",
        type=_number,
        metavar="OHM",
        help="the wire's resistance, ohm (measured with a meter): what the power is computed "
        "with where the records log no V/I (default: the prior's, from its geometry)",
    )
    rec.add_argument("--actuator", help="the actuator of the logs (default: their only one)")
    rec.add_argument("--levels", type=_integer, default=13, help="curves per family (13)")
    rec.add_argument("--starts", type=_integer, default=8, help="LM starts per curve (8)")
    rec.add_argument(
        "--shape",
        choices=("monotone", "free"),
        default="monotone",
        help="monotone curves (default; the residual it leaves is reported) or curves that "
        "follow a non-monotone branch",
    )
    rec.add_argument(
        "--keep-thermal",
        action="store_true",
        help="keep the prior's time constant (no fit from the strain or a measured temperature)",
    )
    rec.add_argument("--plot", type=Path, help="write the fit's figure (PNG): coverage, records")
    rec.add_argument("--json", action="store_true", help="the fit's report as JSON on stdout")
    f.add_argument("--force", action="store_true", help="overwrite OUT")
    f.add_argument("--quiet", action="store_true", help="no curve table")
    f.set_defaults(func=cmd_fit)


def cmd_fit(args: argparse.Namespace) -> int:
    """Runs `smactl fit`."""
    require("scipy", *(["matplotlib"] if args.plot is not None else []))
    from smactl.model import ModelError, save_model

    try:
        _check_output(args.out, args.force, "model file")
        if len(args.log) == 1 and is_identification_log(args.log[0]):
            model = fit_from_log(args.log[0], thermal=_thermal(args.thermal))
            save_model(model, args.out)
        else:
            return fit_from_records(args, _thermal(args.thermal))
    except (IdentifyError, ModelError, _core.SmactlError, OSError) as e:
        fail(_one_line(e))
    if not args.quiet:
        _print_table(model)
    print(f"fitted {len(curve_table(model))} curves from {args.log[0]}\nmodel: {args.out}")
    return 0


def _prior(args: argparse.Namespace, thermal: _core.ThermalParams | None, rec: Recording) -> Any:
    """The thermal prior in the records' input kind: --thermal, else --wire's geometry (no
    latent heat: from strain alone it cannot be told; a measured temperature fits it)."""
    if thermal is None:
        if args.wire is None:
            raise IdentifyError(
                "fitting from records needs the wire: --wire DIAMETER_M LENGTH_M (or --thermal "
                "FILE.json with its thermal parameters)"
            )
        thermal = thermal_for_wire(args.wire[0], args.wire[1], 0.0)
    if args.resistance is not None:
        if not (math.isfinite(args.resistance) and args.resistance > 0):
            raise IdentifyError(f"--resistance {args.resistance}: expected a resistance > 0 ohm")
        doc = {**json.loads(thermal.to_json()), "resistance_ohm": args.resistance}
        thermal = _core.ThermalParams.from_json(json.dumps(doc))
    if thermal.input != rec.input_kind or (
        rec.input_kind == "pwm" and not math.isclose(thermal.supply_v, rec.supply_v)
    ):
        try:
            thermal = thermal.with_input(
                rec.input_kind, rec.supply_v if rec.input_kind == "pwm" else 0.0
            )
        except _core.SmactlError as e:
            raise IdentifyError(f"{rec.source}: its input ({rec.input_kind}): {e}") from e
    return thermal


def report(fit: RecordsFit) -> dict[str, Any]:
    """What `--json` prints: the form, coverage, thermal fit, errors, the shape's residual."""
    return {
        "form": fit.form,
        "covered": fit.covered,
        "temperature_range_c": [fit.cold_c, fit.hot_c],
        "direction": fit.direction,
        "branches": [
            {
                "kind": b.kind,
                "level_c": b.level_c,
                "major": b.major,
                "samples": len(b),
                "records": list(b.records),
            }
            for b in fit.branches
        ],
        "open_loop_rms": fit.open_loop_rms,
        "shape_residual": {k: {"rms": v[0], "max": v[1]} for k, v in fit.shape_residual.items()},
        "thermal_fit": fit.thermal_fit,
    }


def _print(fit: RecordsFit, recs: list[Recording]) -> None:
    f = fit.form
    print(
        f"curves: FOA {f['foa']['measured']} measured + {f['foa']['derived']} derived, "
        f"FOD {f['fod']['measured']} measured + {f['fod']['derived']} derived (scaled-major rule)"
    )
    print(
        f"Preisach plane covered by the data ({fit.cold_c:.1f} to {fit.hot_c:.1f} C): "
        f"FOA {100 * fit.covered['foa']:.0f} %, FOD {100 * fit.covered['fod']:.0f} %"
    )
    for b in fit.branches:
        kind = "major" if b.major else "first-order"
        print(
            f"  {b.kind.upper()} at {b.level_c:6.1f} C ({kind}, {len(b)} samples): "
            f"{', '.join(b.records)}"
        )
    if fit.direction > 0:
        print(
            "note: the strain rises as the wire heats; a wire under a bias load contracts when "
            "heated: is the mapping's output sign right ([output] sign)?"
        )
    worst = max(fit.shape_residual.items(), key=lambda kv: kv[1][0], default=None)
    if worst is not None:
        print(
            f"monotone shape leaves at most {worst[1][0]:.2e} RMS ({worst[1][1]:.2e} max) on "
            f"{worst[0].upper()} (--shape free follows it)"
        )
    tf = fit.thermal_fit
    print(f"thermal: {tf.get('identified')}")
    if "time_constant_s" in tf:
        line = f"  time constant {tf['time_constant_s']:.3g} s"
        if "prior_time_constant_s" in tf:
            line += f" (prior {tf['prior_time_constant_s']:.3g} s)"
        print(line)
    if "sensitivity" in tf:
        print("  RMS x " + ", ".join(f"{k} {v:.2f}" for k, v in tf["sensitivity"].items()))
    held = [r.name for r in recs if r.held_out]
    print(
        "open-loop RMS (strain): " + ", ".join(f"{k} {v:.2e}" for k, v in fit.open_loop_rms.items())
    )
    if held:
        print(f"held out (not fitted; smactl predict MODEL LOG to judge): {', '.join(held)}")


def _plot(fit: RecordsFit, recs: list[Recording], path: Any) -> None:
    from smactl.experiments.plots import records_fit

    doc = json.loads(fit.model.to_json())
    levels = {k: [(c["level_c"], "rule" in c) for c in doc[k]["curves"]] for k in ("foa", "fod")}
    series = []
    for r in recs:
        if r.held_out:
            continue
        t = estimate_temperatures(fit.model.thermal, r.ts, r.applied, r.resistance_ohm)
        series.append((r.name, r.t, r.strain, npm_predict(fit.model, t, float(t[0]))))
    records_fit(fit.grids, fit.cold_c, fit.hot_c, levels, series, out=path)


def fit_from_records(args: argparse.Namespace, thermal: _core.ThermalParams | None) -> int:
    """Runs `smactl fit` on records (see `smactl.cli.commands.identify.cmd_fit`)."""
    from smactl.model import save_model

    recs = read_recordings(list(args.log), args.actuator)
    prior = _prior(args, thermal, recs[0])
    settings = RecordsFitSettings(
        levels=args.levels,
        starts=args.starts,
        shape=args.shape,
        time_constant=not args.keep_thermal,
    )
    say = (lambda _m: None) if (args.quiet or args.json) else (lambda m: print(m, flush=True))
    fit = fit_records(recs, prior, settings, progress=say)
    save_model(fit.model, args.out)
    if args.plot is not None:
        _plot(fit, recs, args.plot)
    if args.json:
        print(json.dumps(_finite(report(fit)), indent=2, default=_json_default, allow_nan=False))
        return 0
    if not args.quiet:
        _print(fit, recs)
    print(f"model: {args.out}" + (f"\nplot: {args.plot}" if args.plot else ""))
    return 0


def _finite(x: Any) -> Any:
    """`x` with every non-finite number as None (JSON has no NaN or infinity)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating) and not math.isfinite(float(x)):
        return None
    return x


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(type(x).__name__)
