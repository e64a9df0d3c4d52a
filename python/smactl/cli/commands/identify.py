"""`smactl identify`: identify a wire into a model file (SPEC section 4).

    smactl identify [--config FILE | --backend sim --preset NAME --seed N] [--actuator NAME]
                    [--i-min A] [--i-max A] [--levels N] [--rate A/S] [--dwell S] [--settle S]
                    [--thermal FILE.json] --out MODEL.json [--log LOG.mcap] [--force]

`identify` runs the protocol (smactl.model.identify) on the backend, with a progress bar,
records it to an MCAP log (default: the model's name with `.mcap`) and writes the fitted model.
A simulated backend runs as fast as the CPU allows; a hardware backend is paced on a monotonic
clock.
`smactl fit` is `smactl.cli.commands.fit`. Errors are one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from smactl import _core
from smactl._lazy import require
from smactl.cli.commands import add_command
from smactl.cli.commands.common import fail, finite_argument, options_argument, read_options
from smactl.daq.base import DaqBackend
from smactl.mcaplog import LogAttachment
from smactl.model.identify import (
    IdentifyError,
    IdentifySettings,
    current_range,
    curve_table,
    identify,
    thermal_for_backend,
    thermal_from_json,
    with_latent_heat,
)
from smactl.progress import phases

DEFAULT_ACTUATOR = "wire"


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _number(text: str) -> float:
    return finite_argument(
        text, f"expected a number, got {text!r}", f"expected a finite number, got {text!r}"
    )


def register(sub: Any) -> None:
    """Adds `identify`."""
    p = add_command(
        sub,
        "identify",
        description="Runs the identification protocol (13 FOD and 13 FOA curves from 150 to "
        "500 mA at 5 mA/s by default) on a DAQ backend, records it to MCAP and fits the model "
        "file. Without --config: the simulated wire (sim backend).",
    )
    src = p.add_argument_group("backend")
    src.add_argument("--config", type=Path, help="daemon config (TOML): backend and actuator")
    src.add_argument("--backend", help="backend without a config: sim (default) or module:Class")
    options_argument(src)
    src.add_argument(
        "--plant",
        "--preset",
        dest="plant",
        help="sim: the wire, a plant preset or a JSON/TOML file of `preset` and `params` "
        "(docs/plant.md; default flexinol_90c)",
    )
    src.add_argument("--seed", type=_integer, help="sim: noise seed (default 0)")
    src.add_argument(
        "--actuator", help=f"actuator name (default: the config's first, else {DEFAULT_ACTUATOR})"
    )
    prot = p.add_argument_group(
        "protocol (defaults: the thesis's; the current range carried to the wire's thermal "
        "model, see docs/identification.md)"
    )
    prot.add_argument(
        "--i-min",
        type=_number,
        help="lowest input, in its unit (A for current, the default 0.15; a duty, V or W)",
    )
    prot.add_argument(
        "--i-max", type=_number, help="highest input, in its unit (default 0.5 A for current)"
    )
    prot.add_argument("--levels", type=_integer, help="curves per family (default 13)")
    prot.add_argument(
        "--rate", type=_number, help="ramp rate, the input's unit per s (default 0.005 A/s)"
    )
    prot.add_argument("--dwell", type=_number, help="hold at each reversal, s (default 0)")
    prot.add_argument("--settle", type=_number, help="hold after each curve, s (default 30)")
    prot.add_argument("--ts", type=_number, help="sample period, s (default: config, else 0.03)")
    prot.add_argument("--starts", type=_integer, help="LM starts per curve (default 8)")
    p.add_argument(
        "--thermal",
        type=Path,
        help="thermal parameters (JSON, keys of ThermalParams); default: Table 2.1, scaled to "
        "the simulated wire's geometry, with Flexinol's latent heat",
    )
    p.add_argument(
        "--latent-heat",
        type=_number,
        metavar="J_PER_G",
        help="latent heat of the wire's transformation, J/g: the fit tries 0 to 4/3 of it and "
        "keeps what predicts the protocol's check best (default: 24.18, Flexinol's, unless "
        "--thermal gives one; 0: none, no search; see docs/identification.md)",
    )
    p.add_argument("--out", type=Path, required=True, help="model file to write (JSON)")
    p.add_argument("--log", type=Path, help="MCAP log to write (default: OUT with .mcap)")
    p.add_argument("--force", action="store_true", help="overwrite OUT and LOG")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no curve table")
    p.set_defaults(func=cmd_identify)


def _one_line(err: BaseException) -> str:
    lines = (line.strip().removeprefix("- ") for line in str(err).splitlines())
    return "; ".join(line for line in lines if line).replace(":; ", ": ")


def _settings(
    args: argparse.Namespace,
    limits: tuple[float, float] | None,
    ts: float | None,
    thermal: _core.ThermalParams,
) -> IdentifySettings:
    """The protocol: the flags over the defaults, the current range defaulting to the
    configured limits, else to the thesis's range carried to the wire (`current_range`)."""
    kw: dict[str, Any] = {}
    kw["i_min_a"], kw["i_max_a"] = limits if limits is not None else current_range(thermal)
    if ts is not None:
        kw["ts"] = ts
    for arg, key in (
        ("i_min", "i_min_a"),
        ("i_max", "i_max_a"),
        ("levels", "levels"),
        ("rate", "rate_a_per_s"),
        ("dwell", "dwell_s"),
        ("settle", "settle_s"),
        ("ts", "ts"),
        ("starts", "starts"),
    ):
        v = getattr(args, arg)
        if v is not None:
            kw[key] = v
    s = IdentifySettings(**kw)
    s.validate()
    if limits is not None:
        lo, hi = limits
        for name, v in (("--i-min", s.i_min_a), ("--i-max", s.i_max_a)):
            if not lo <= v <= hi:
                if thermal.input == "current":
                    raise IdentifyError(
                        f"{name} {v} A is outside the actuator's configured current range "
                        f"[u_min_a, u_max_a] = [{lo}, {hi}] A"
                    )
                unit = thermal.input_unit
                raise IdentifyError(
                    f"{name} {v} {unit} is outside the actuator's configured {thermal.input} "
                    f"range [u_min, u_max] = [{lo}, {hi}] {unit}"
                )
    return s


def _check_output(path: Path, force: bool, what: str) -> None:
    if path.exists() and not force:
        raise IdentifyError(f"{what} {path} exists (use --force to overwrite)")


def _thermal(path: Path | None) -> _core.ThermalParams | None:
    if path is None:
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise IdentifyError(f"--thermal {path}: cannot read: {e.strerror or e}") from e
    return thermal_from_json(text, f"--thermal {path}")


@dataclass
class _Source:
    """What `identify` runs on: the backend, the actuator, what to open, the configured limits
    and period (None without a config), the provenance and the attachments."""

    daq: DaqBackend
    actuator: str
    names: list[str]
    sensors: list[str]
    limits: tuple[float, float] | None
    ts: float | None
    info: dict[str, Any]
    attachments: list[LogAttachment]
    #: The actuator's configured `(input, supply_v)`, None where the config names none: the
    #: protocol then runs in that input's unit.
    drive: tuple[str, float] | None = None


def _backend(args: argparse.Namespace) -> _Source:
    from smactl.daq.base import DaqError
    from smactl.daq.plugins import create_backend
    from smactl.daq.sim import SimBackend, load_plant

    if args.config is not None:
        for flag in ("backend", "plant", "seed", "backend_options"):
            if getattr(args, flag) is not None:
                what = "--options" if flag == "backend_options" else f"--{flag}"
                raise IdentifyError(f"{what} cannot be combined with --config (the config says)")
        from smactl.config.load import load_config

        cfg = load_config(args.config)
        names = cfg.actuator_names()
        if not names:
            raise IdentifyError(f"{args.config}: no [[actuator]] to identify")
        actuator = args.actuator or names[0]
        act = cfg.get_actuator(actuator)
        if act is None:
            raise IdentifyError(
                f"--actuator {actuator!r}: not in {args.config} (actuators: {', '.join(names)})"
            )
        daq = create_backend(cfg.daq.backend, cfg.daq.options)
        info: dict[str, Any] = {"name": cfg.daq.backend, "config": Path(args.config).name}
        att = [LogAttachment("config.toml", (cfg.text or "").encode(), "application/toml")]
        drive = None if act.input is None else (act.input, act.supply_v or 0.0)
        return _Source(
            daq,
            actuator,
            names,
            cfg.sensor_names(),
            act.limits(),
            cfg.daemon.period_s,
            info,
            att,
            drive,
        )
    actuator = args.actuator or DEFAULT_ACTUATOR
    name = args.backend or "sim"
    if name == "sim":
        if args.backend_options is not None:
            raise IdentifyError("--options is for a module:Class backend (sim: --plant, --seed)")
        seed = 0 if args.seed is None else args.seed
        if not 0 <= seed < 1 << 64:
            raise IdentifyError(f"--seed {seed}: must be in [0, 2^64)")
        try:
            wire = load_plant(args.plant or "flexinol_90c")
        except DaqError as e:
            raise IdentifyError(f"--plant {e}") from e
        daq = SimBackend({actuator: replace(wire, seed=seed)})
        info = {"name": "sim", **wire.info(), "seed": seed}
    else:
        for flag in ("plant", "seed"):
            if getattr(args, flag) is not None:
                raise IdentifyError(f"--{flag} applies to the sim backend only, not {name!r}")
        daq = create_backend(name, read_options(args.backend_options))
        info = {"name": name}
    return _Source(daq, actuator, [actuator], [], None, None, info, [])


def _print_table(model: _core.Model) -> None:
    print(f"{'curve':<7} {'level_c':>8} {'level_a':>8} {'samples':>7} {'rms':>9}")
    for r in curve_table(model):
        print(
            f"{r['kind'].upper()} {r['index']:<3} {r['level_c']:8.2f} "
            f"{_level(r['level_current_a'])} {r['samples']:7d} {r['rms']:9.2e}"
        )


def _level(v: float | None) -> str:
    return f"{v:8.4f}" if v is not None else f"{'derived':>8}"


def cmd_identify(args: argparse.Namespace) -> int:
    """Runs `smactl identify`."""
    require("scipy")  # the fit, after the protocol's minutes
    from smactl.config.problems import ConfigError
    from smactl.daq.base import DaqError
    from smactl.daq.plugins import PluginError
    from smactl.model import ModelError, save_model

    log_path = args.log if args.log is not None else args.out.with_suffix(".mcap")
    try:
        if log_path.resolve() == args.out.resolve():
            raise IdentifyError(f"--log and --out are the same file: {log_path}")
        _check_output(args.out, args.force, "model file")
        _check_output(log_path, args.force, "log")
        src = _backend(args)
        daq, actuator, info = src.daq, src.actuator, src.info
        thermal = _thermal(args.thermal) or thermal_for_backend(daq, actuator)
        if src.drive is not None:
            try:
                thermal = thermal.with_input(*src.drive)
            except _core.SmactlError as e:
                raise IdentifyError(f"actuator {actuator!r}: {e}") from e
        if args.latent_heat is not None:
            thermal = with_latent_heat(thermal, args.latent_heat)
        settings = _settings(args, src.limits, src.ts, thermal)
        daq.open(src.names, src.sensors)
        try:
            others = {n: 0.0 for n in src.names if n != actuator}
            if others:
                daq.command(others)
            if args.force:
                log_path.unlink(missing_ok=True)
            total = round(settings.duration_s() / settings.ts)
            if not args.quiet:  # before it starts: a real wire takes this long
                print(
                    f"identify {actuator}: {2 * settings.levels} curves, "
                    f"{settings.duration_s() / 60:.1f} min of protocol ({total} periods of "
                    f"{settings.ts * 1e3:g} ms), then the fit",
                    file=sys.stderr,
                    flush=True,
                )
            protocol, fitting = f"identify {actuator}: protocol", f"identify {actuator}: fit"
            report = phases(not args.quiet, units={fitting: "curve"})
            try:
                result = identify(
                    daq,
                    actuator,
                    settings,
                    thermal,
                    log_path=log_path,
                    backend_info={**info, "hardware": bool(daq.hardware)},
                    attachments=src.attachments,
                    progress=lambda done, n: report(protocol, done, n),
                    fit_progress=lambda done, n: report(fitting, done, n),
                )
            finally:
                report.close()
        finally:
            daq.close()
        save_model(result.model, args.out)
    except (
        IdentifyError,
        ConfigError,
        PluginError,
        DaqError,
        ModelError,
        _core.SmactlError,
        OSError,
    ) as e:
        fail(_one_line(e))
    if not args.quiet:
        _print_table(result.model)
    what = ", ".join(f"{k} {v}" for k, v in info.items() if k != "name")
    print(
        f"identified {actuator!r} on {info['name']}{f' ({what})' if what else ''}: "
        f"{len(curve_table(result.model))} curves, {settings.duration_s() / 60:.1f} min of "
        f"protocol in {result.run_s:.1f} s, fitted in {result.fit_s:.1f} s"
    )
    print(f"model: {args.out}\nlog: {log_path}")
    sys.stdout.flush()
    return 0
