"""`smactl sensor ...`: the sensing commands, as functions of parsed arguments.

`add_subcommands(parser)` adds `calibrate|gauge-factor|report` to the `sensor` parser; each
sets `func`, which returns the exit status (0 ok, 2 bad input). The commands read MCAP logs with
the topics of `smactl.sensing.logs`:

- `smactl sensor calibrate LOG.mcap --out T.json [--warmup W1.mcap W2.mcap] [--id ID]`
- `smactl sensor gauge-factor LOG.mcap [--plot GF.png] [--json]`
- `smactl sensor report LOG.mcap [--calibration T.json] [--out DIR] [--json]`
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from smactl import _core
from smactl.sensing import pipeline
from smactl.sensing.files import CalibrationFileError, load_calibration
from smactl.sensing.logs import LogError, read_log


def _fail(err: TextIO, what: str, e: Exception) -> int:
    print(f"smactl sensor {what}: error: {e}", file=err)
    return 2


def _dump(x: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(type(o).__name__)

    return json.dumps(x, indent=2, default=default)


def calibrate_cmd(
    args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr
) -> int:
    """Fits T (and, with --warmup logs, the drift model) from a calibration log; writes --out."""
    try:
        bridge = _core.BridgeParams(
            args.excitation_v, args.r1_over_r2, args.amp_gain, args.gauge_factor
        )
        cal, fit = pipeline.calibrate_from_log(
            args.log,
            args.id,
            bridge,
            args.warmup or (),
            args.holdout,
            lowpass_hz=args.lowpass_hz,
        )
        cal.provenance["command"] = "smactl sensor calibrate " + " ".join(
            str(a) for a in getattr(args, "argv", []) or [args.log]
        )
        cal.save(args.out)
    except (LogError, CalibrationFileError, ValueError, OSError) as e:
        return _fail(err, "calibrate", e)
    for w in fit.warnings():
        print(f"smactl sensor calibrate: warning: {w}", file=err)
    print(f"T (N/V), fitted on {fit.n_fit} samples of {args.log}:", file=out)
    for i, name in enumerate("xy"):
        row = ", ".join(
            f"{v:9.4f} +- {s:.4f}" for v, s in zip(fit.t[i], fit.t_standard_error[i], strict=True)
        )
        print(f"  F{name}: [{row}]", file=out)
    print(
        f"residual RMS: {1000 * fit.residual_rms_n[0]:.1f} / {1000 * fit.residual_rms_n[1]:.1f} mN"
        f"; condition number {fit.condition_number:.1f} (scaled {fit.condition_number_scaled:.1f})",
        file=out,
    )
    if fit.holdout:
        h = fit.holdout["rms_n"]
        print(
            f"held back {fit.n_holdout} samples: RMS {1000 * h[0]:.1f} / {1000 * h[1]:.1f} mN",
            file=out,
        )
    if cal.drift:
        print(f"drift model: tau {cal.drift.tau_s[0]:.1f} s, {cal.drift.tau_s[1]:.1f} s", file=out)
    print(f"wrote {args.out}", file=out)
    return 0


def gauge_factor_cmd(
    args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr
) -> int:
    """The gauge factor (3.3) of a stretch-test log, with its interval, hysteresis, linearity."""
    try:
        log = read_log(args.log, args.id)
        m = pipeline.analyse(log)
        if m["kind"] != "sensing-gauge-factor":
            raise LogError(f"{args.log}: no /sensor/{log.sensor_id}/stretch topic")
        if args.plot:
            from smactl.sensing import report  # the `plots` extra (matplotlib)

            report.figure_gauge_factor(m, Path(args.plot))
    except (LogError, ValueError, OSError) as e:
        return _fail(err, "gauge-factor", e)
    m = pipeline.strip_series(m)
    if args.json:
        print(_dump(m), file=out)
    else:
        lo, hi = m["ci95"]
        print(
            f"gauge factor {m['gauge_factor']:.4f} (95 % CI {lo:.4f}-{hi:.4f}, "
            f"{len(m['cycle_gauge_factors'])} cycles to {100 * m['max_strain']:.2f} %)",
            file=out,
        )
        print(
            f"R0 {m['r0_ohm']:.3f} ohm; hysteresis {100 * m['hysteresis_fs']:.2f} % FS; "
            f"linearity {100 * m['linearity_fs']:.2f} % FS",
            file=out,
        )
    return 0


def report_cmd(args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    """The metrics of one experiment's log (and its figure with --out), beside the thesis's."""
    from smactl.sensing import report  # the `plots` extra (matplotlib)

    try:
        cal = load_calibration(args.calibration) if args.calibration else None
        log = read_log(args.log, args.id)
        m = pipeline.analyse(log, cal)
        if args.out:
            key = {
                "sensing-gauge-factor": "gauge_factor",
                "sensing-calibration": "calibration",
                "sensing-validation": "validation",
                "sensing-orientations": "orientations",
                "sensing-resolution": "resolution",
                "sensing-drift-switch-on": "drift_switch_on",
                "sensing-drift-warm": "drift_warm",
            }.get(m["kind"])
            if key == "drift_warm":
                figs = report.figures({"drift_switch_on": m}, Path(args.out))
            elif key:
                figs = report.figures({key: m}, Path(args.out))
            else:
                figs = {}
            m["figures"] = figs
    except (LogError, CalibrationFileError, ValueError, OSError) as e:
        return _fail(err, "report", e)
    m = pipeline.strip_series(m)
    if args.json:
        print(_dump(m), file=out)
    else:
        summary = report.summary({_result_key(m["kind"]): m})
        print(report.markdown(summary, m.get("figures")), file=out)
    return 0


def _result_key(kind: str) -> str:
    return kind.removeprefix("sensing-").replace("-", "_")


def add_subcommands(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Adds the three subcommands to `sensor`'s parser `p`; each sets `func(args) -> int`."""
    sub = p.add_subparsers(dest="sensor_command", required=True)

    c = sub.add_parser("calibrate", help="fit T (3.11) from a calibration log")
    c.add_argument("log", type=Path)
    c.add_argument("--out", type=Path, required=True, help="calibration file to write (T.json)")
    c.add_argument("--id", help="sensor channel (if the log has several)")
    c.add_argument("--warmup", type=Path, nargs="*", help="no-load switch-on logs: fit the drift")
    c.add_argument("--holdout", type=float, default=0.25, help="fraction held back (default 0.25)")
    c.add_argument("--excitation-v", type=float, default=5.0)
    c.add_argument("--r1-over-r2", type=float, default=1.0)
    c.add_argument("--amp-gain", type=float, default=176.0)
    c.add_argument("--gauge-factor", type=float, default=3.56)
    c.add_argument(
        "--lowpass-hz",
        type=float,
        default=60.0,
        help="the chain's RC cut-off, applied to the reference before the fit (0: off)",
    )
    c.set_defaults(func=calibrate_cmd)

    g = sub.add_parser("gauge-factor", help="the gauge factor (3.3) of a stretch-test log")
    g.add_argument("log", type=Path)
    g.add_argument("--id")
    g.add_argument("--plot", type=Path, help="write the figure (PNG)")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=gauge_factor_cmd)

    r = sub.add_parser("report", help="the metrics of an experiment's log")
    r.add_argument("log", type=Path)
    r.add_argument("--id")
    r.add_argument("--calibration", type=Path, help="calibration file (default: the log's)")
    r.add_argument("--out", type=Path, help="directory for the figure")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=report_cmd)
    return p


def main(argv: list[str] | None = None) -> int:
    """`python -m smactl.sensing.cli ...` until the main CLI wires `sensor` in."""
    parser = argparse.ArgumentParser(prog="smactl")
    add_subcommands(parser.add_subparsers(dest="command", required=True).add_parser("sensor"))
    args = parser.parse_args(argv)
    args.argv = argv if argv is not None else sys.argv[1:]
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
