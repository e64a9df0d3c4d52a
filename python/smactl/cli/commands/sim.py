"""`smactl sim` (one experiment in closed loop on the simulated wire, faster than real time, to
MCAP, its tracking figures beside the oracle's floor), `smactl demo` (everything, with the
report) and `smactl evaluate` (wires x seeds x scenarios, against the PID and the floor)."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from smactl import experiments
from smactl._lazy import require
from smactl.cli.commands import add_command
from smactl.cli.commands.common import (
    ExitCode,
    fail,
    options_argument,
    progress_bar,
    read_options,
)
from smactl.daq.base import DaqBackend, DaqError
from smactl.daq.plugins import PluginError, create_backend
from smactl.daq.sim import PlantConfig, load_plant
from smactl.experiments.scenarios import Scenario, ScenarioError
from smactl.model import ModelError, load_model
from smactl.model.identify import IdentifyError


def _plant(spec: str) -> PlantConfig:
    try:
        return load_plant(spec)
    except DaqError as e:
        fail(f"--plant {e}")


def _scenario(spec: str | None) -> Scenario | None:
    from smactl.experiments import scenarios

    try:
        return None if spec is None else scenarios.load(spec)
    except ScenarioError as e:
        fail(f"--scenario {e}")


def _sim(args: argparse.Namespace) -> int:
    try:
        model = load_model(args.model)
    except ModelError as e:
        fail(str(e))
    plant = _plant(args.plant)
    scenario = _scenario(args.scenario)
    controller = args.controller or (
        "none" if args.experiment in experiments.OPEN_LOOP else "anpmpc"
    )
    out = args.out or experiments.log_name(args.experiment, controller)
    length = experiments.define(args.experiment).duration_s
    if args.duration is not None and not (args.duration > 0):
        fail(f"--duration {args.duration!r}: must be a positive number of seconds")
    total = round(min(length, args.duration or length) / experiments.TS)
    closed = args.experiment not in experiments.OPEN_LOOP
    with_floor = closed and controller != experiments.ORACLE and not args.no_floor

    options = read_options(args.backend_options)
    if args.backend_options is not None and args.backend is None:
        fail("--options needs --backend")

    def one(ctrl: str, path: str | Path) -> experiments.RunResult:
        update, bar = progress_bar(total, f"{args.experiment} {ctrl}", not args.quiet)
        try:
            # A fresh backend per run (the floor's too): a backend is opened once.
            backend = None if args.backend is None else create_backend(args.backend, options)
            return experiments.run(
                args.experiment,
                ctrl,
                model,
                path,
                plant=plant,
                seed=args.seed,
                preset=args.preset,
                settings_json=args.settings,
                duration_s=args.duration,
                progress=update,
                scenario=scenario,
                backend=backend,
            )
        except (ValueError, FileExistsError, DaqError, PluginError) as e:
            fail(str(e))
        finally:
            bar.close()

    res = one(controller, out)
    print(
        f"{res.path}: {res.samples} periods ({res.samples * experiments.TS:.0f} s simulated) "
        f"in {res.wall_s:.1f} s"
    )
    if closed:
        _print_figures(res.path, controller, one if with_floor else None)
    return 0


def _print_figures(path: Path, controller: str, run_floor: Any) -> None:
    """The run's tracking figures beside the oracle's on the same wire, seed and scenario
    (`run_floor(controller, path)` runs it; None: --no-floor)."""
    from smactl.experiments.report import floor_rows
    from smactl.runlog import RunData

    floor = None
    if run_floor is not None:
        with tempfile.TemporaryDirectory(prefix="smactl-floor-") as d:
            floor_log = run_floor(experiments.ORACLE, Path(d) / "floor.mcap").path
            floor = RunData.from_mcap(floor_log)
    rows = floor_rows(RunData.from_mcap(path), floor)
    head = ["figure", controller, "floor (oracle)", f"{controller} / floor"]
    width = max(len(r[0]) for r in [head, *rows])
    for r in [head, *rows]:
        print(f"{r[0]:<{width}}  " + "  ".join(f"{c:>14}" for c in r[1:]))
    if controller == experiments.ORACLE:
        print("(this run is the oracle: the floor itself)")
    elif floor is None:
        print("(--no-floor: the oracle was not run)")


def _demo(args: argparse.Namespace) -> int:
    # The identification's fit, the report's figures and its HTML page.
    require("scipy", "matplotlib", "markdown_it")
    from smactl.experiments.demo import run_demo
    from smactl.progress import phases

    backend = None
    if args.backend is not None:
        spec, options = args.backend, read_options(args.backend_options)
        try:  # refused here, with its reason, not halfway through the demo
            create_backend(spec, options)
        except (DaqError, PluginError) as e:
            fail(str(e))

        def backend() -> DaqBackend:
            return create_backend(spec, options)

    elif args.backend_options is not None:
        fail("--options needs --backend")
    report = phases(enabled=not args.quiet)
    try:
        res = run_demo(
            args.out,
            plant=_plant(args.plant),
            seed=args.seed,
            preset=args.preset,
            sensing=not args.no_sensing,
            progress=report,
            backend=backend,
        )
    except (ValueError, DaqError, PluginError, IdentifyError) as e:
        fail(str(e), ExitCode.FAILED)
    finally:
        report.close()
    print(f"report: {res.report}")
    print(f"model:  {res.model}")
    print(f"logs:   {len(res.logs)} in {res.out_dir}")
    print(f"time:   {res.timings_s['total']:.1f} s", file=sys.stderr)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from smactl.experiments import evaluate as ev

    try:
        grid = ev.Grid(
            wires=ev.parse_list(args.presets, "--presets"),
            experiments=ev.parse_list(args.experiments, "--experiments"),
            scenarios=ev.parse_list(args.scenarios, "--scenarios"),
            seeds=ev.parse_list(args.seeds, "--seeds", int),
            duration_s=args.duration,
            backends=ev.parse_list(args.backends or "", "--backends"),
            backend_options=read_options(args.backend_options),
        )
        grid.check()
    except (ValueError, DaqError, PluginError) as e:
        fail(str(e))
    if not 1 <= args.jobs <= 64:
        fail(f"--jobs {args.jobs}: must be 1..64")
    model = None
    if args.model is not None:
        try:
            model = load_model(args.model)
        except ModelError as e:
            fail(str(e))
    progress, bar = progress_bar(0, "evaluate", not args.quiet, unit="run")
    try:
        res = ev.evaluate(grid, args.out, model=model, jobs=args.jobs, progress=progress)
    except (ValueError, DaqError, PluginError, OSError) as e:
        fail(str(e))
    finally:
        bar.close()
    print(ev.table(res))
    print(f"\njson: {res.json_path}\ncsv:  {res.csv_path}\nlogs: {res.out_dir / 'logs'}")
    return 0


def _backend_arguments(p: argparse.ArgumentParser, flag: str, metavar: str, text: str) -> None:
    """`flag` (third-party simulated backends) and `--options` (their keyword arguments)."""
    p.add_argument(flag, metavar=metavar, help=text)
    options_argument(p, flag)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--plant",
        default="flexinol_90c",
        help="the simulated wire: a preset, or a JSON/TOML file of `preset` and the `params` "
        "that differ from it (docs/plant.md; default %(default)s)",
    )
    p.add_argument("--seed", type=int, default=1, help="noise seed (default %(default)s)")
    p.add_argument(
        "--preset",
        default="default",
        choices=["default", "thesis"],
        help="controller settings: measured defaults or the thesis's as published",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    """Adds `sim` and `demo`."""
    p = add_command(
        sub,
        "sim",
        description="Runs one of the thesis's experiments in closed loop (or open loop) on the "
        "simulated wire as fast as the CPU allows and logs it to MCAP.",
    )
    p.add_argument("experiment", choices=experiments.EXPERIMENTS)
    p.add_argument(
        "--model",
        required=True,
        help="model file (from `smactl identify`); the currents stay in the range it was "
        "identified over unless --settings sets u_min_a / u_max_a",
    )
    p.add_argument(
        "--controller",
        choices=[*experiments.CONTROLLERS, experiments.ORACLE, "none"],
        help="anpmpc (default), pid, or oracle (the physical floor: bang-bang on the simulated "
        "wire's true strain); none for open-loop-random",
    )
    p.add_argument(
        "--settings", help='controller settings as a JSON patch, e.g. \'{"mpc": {"n2": 10}}\''
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S simulated seconds (default: the whole experiment; steps is 880 s)",
    )
    p.add_argument("--out", help="log file (default EXPERIMENT--CONTROLLER.mcap)")
    p.add_argument(
        "--scenario",
        metavar="NAME|FILE",
        help="the disturbances: none, tube-stage, wave-load or a scenario file "
        "(docs/experiments.md; default: the experiment's own, tube-stage for "
        "sine-0.05hz-disturbed, none for the others); seeded variations use --seed",
    )
    _backend_arguments(
        p,
        "--backend",
        "MODULE:CLASS",
        "run on a third-party simulated backend instead of the sim one (--plant unused; "
        "its disturbances through its optional schedule_disturbances, docs/plugins.md)",
    )
    p.add_argument(
        "--no-floor",
        action="store_true",
        help="do not run the oracle: by default a closed-loop run is followed by the oracle's "
        "on the same wire, seed and scenario (its log discarded; it takes about as long as "
        "the run), so each tracking figure is printed beside its floor",
    )
    _common(p)
    p.set_defaults(func=_sim)

    d = add_command(
        sub,
        "demo",
        description="Identifies the simulated wire, runs the thesis's experiments with the "
        "ANPMPC and the PID baseline, calibrates the simulated sensorized shaft, and writes "
        "one MCAP log per experiment and controller, the model and report.md into OUT.",
    )
    d.add_argument("--out", default="demo-out", help="output folder (default %(default)s)")
    d.add_argument("--no-sensing", action="store_true", help="skip the force-sensing part")
    _backend_arguments(
        d,
        "--backend",
        "MODULE:CLASS",
        "identify and run a third-party simulated wire instead of the sim one (--plant "
        "unused; a fresh backend per run; docs/plugins.md)",
    )
    _common(d)
    d.set_defaults(func=_demo)

    e = add_command(
        sub,
        "evaluate",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Runs each closed-loop experiment on each simulated wire, under each "
        "disturbance scenario, with each plant seed, three times: the ANPMPC, the PID and the "
        "oracle (the physical floor: bang-bang on the wire's true strain). Prints the RMS "
        "errors (over t >= the lead-in, against the true strain) and the ratios ANPMPC/PID, "
        "ANPMPC/floor and PID/floor per cell, then per experiment and scenario their geometric "
        "means and worst values; writes OUT/evaluate.json, OUT/evaluate.csv, the logs "
        "(OUT/logs/WIRE/SCENARIO/seed-N/) and, unless --model, each wire's identified model "
        "(OUT/models/).\n\nexample:\n  smactl evaluate --presets flexinol_90c,"
        "flexinol_90c_thin --seeds 1,2 --scenarios tube-stage,wave-load --out eval",
    )
    e.add_argument(
        "--presets",
        default="flexinol_90c",
        help="wires, comma-separated: plant presets or plant files (docs/plant.md); each is "
        "identified first (seed 1, its own current range) unless --model (default %(default)s)",
    )
    e.add_argument(
        "--experiments",
        default="sine-0.05hz-disturbed",
        help=f"closed-loop experiments, comma-separated ({', '.join(experiments.CLOSED_LOOP)}; "
        "default %(default)s)",
    )
    e.add_argument(
        "--scenarios",
        default="default,wave-load",
        help="disturbance scenarios, comma-separated: none, tube-stage, wave-load, scenario "
        "files (docs/experiments.md), or default (each experiment's own) (default %(default)s)",
    )
    e.add_argument(
        "--seeds",
        default="1",
        help="plant seeds, comma-separated: the noise and the scenario's seeded variations "
        "(default %(default)s)",
    )
    e.add_argument("--model", help="one model file for every wire instead of identifying each")
    _backend_arguments(
        e,
        "--backends",
        "MODULE:CLASS,...",
        "third-party simulated backends as further wires (needs --model; the seeds vary "
        "the scenarios only; docs/plugins.md, 'Disturbances')",
    )
    e.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="cut every run to its first S simulated seconds (default: whole experiments)",
    )
    e.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="runs in parallel processes (default %(default)s; the runs share nothing)",
    )
    e.add_argument("--out", default="evaluate-out", help="output folder (default %(default)s)")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_evaluate)
