"""The CLI layer, on top of everything: the `smactl` command line (`smactl.cli:main`).

Each subcommand lives in a module under `smactl.cli.commands` and registers itself with
`register(subparsers)`; `smactl.cli.commands.COMMANDS` lists them, and only the module of the
command being run is imported (the others get a placeholder parser holding their help line), so
`smactl set` starts without the imports of `smactl identify`.

May import: every other layer; nothing imports this one.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from smactl import _core
from smactl._lazy import missing_extra
from smactl.cli.commands import COMMANDS
from smactl.cli.commands.common import ExitCode, fail

_EXIT_CODES = (
    "exit codes: " + ", ".join(f"{int(c)} {c.name.lower()}" for c in ExitCode) + " (docs/cli.md)"
)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser. With `argv`, only the module of the command it names is imported (every other
    command a placeholder with its help line); without, every module."""
    parser = argparse.ArgumentParser(
        prog="smactl",
        description="Real-time strain control of SMA wire actuators (adaptive neural Preisach "
        "model + LM MPC) and Nitinol force sensing.",
        epilog=_EXIT_CODES,
    )
    parser.add_argument("--version", action="version", version=f"smactl {_core.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = COMMANDS.get(_command(argv) or "", ("", ""))[0] if argv is not None else None
    for name, (module, summary) in COMMANDS.items():
        if name in sub.choices:
            continue  # added with another command of its module
        if wanted is None or module == wanted:
            importlib.import_module(f"smactl.cli.commands.{module}").register(sub)
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The command `argv` names (the first word that is not an option), if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parses arguments and runs the chosen command; returns the exit code."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(args_in)
        args = parser.parse_args(args_in)
        if not getattr(args, "func", None):
            parser.print_help()
            return ExitCode.USAGE
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return ExitCode.INTERRUPTED
    except ImportError as err:  # an optional package this command needs (the slim install)
        hint = missing_extra(err)
        if hint is None:
            raise
        fail(f"{_command(args_in) or 'smactl'}: {hint}", ExitCode.FAILED)


if __name__ == "__main__":
    sys.exit(main())
