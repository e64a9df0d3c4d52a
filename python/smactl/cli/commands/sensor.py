"""`smactl sensor calibrate|gauge-factor|report`: the Nitinol force-sensing tools (chapter 3),
defined in `smactl.sensing.cli`."""

from __future__ import annotations

from typing import Any

from smactl.cli.commands import add_command


def register(sub: Any) -> None:
    """Adds `sensor` and its subcommands."""
    from smactl.sensing.cli import add_subcommands

    add_subcommands(add_command(sub, "sensor"))
