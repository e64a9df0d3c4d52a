"""The control socket: a local Unix-domain socket speaking JSON lines (docs/protocol.md).

- `protocol`: the wire format (a request line decoded, a reply line encoded), the limits, the
  errors clients see.
- `commands`: what the loop receives (`SetCommand`, `TrajCommand`, ...) and the `/commands`
  record of each request.
- `requests`: what a request means: its schema and its check against the config.
- `transport`: the socket file (0660, created atomically) and the connections, served by one
  `selectors` loop.
- `server`: `ControlServer`, the daemon's side: validate, reply at once, queue for the loop.
- `client`: `ControlClient`, the CLI's side (`smactl.control` is its documented name).

Inside the package, `server` imports the others; `transport`, `requests` and `client` import
`protocol` (and `requests` also `commands`); `protocol` and `commands` import no sibling.
"""

from typing import TYPE_CHECKING

from smactl._lazy import exports

if TYPE_CHECKING:
    from smactl.loop.control.client import ControlClient
    from smactl.loop.control.commands import (
        ClearCommand,
        Command,
        ModeCommand,
        PidCommand,
        ReloadCommand,
        RequestRecord,
        SetCommand,
        StopCommand,
        TrajCommand,
    )
    from smactl.loop.control.protocol import (
        COMMANDS,
        MAX_CLIENTS,
        MAX_LOGGED_REQUEST,
        MAX_PENDING_REPLY_BYTES,
        MAX_REQUEST_BYTES,
        ControlError,
        RefusedError,
    )
    from smactl.loop.control.requests import RequestValidator
    from smactl.loop.control.server import ControlServer

__getattr__, __dir__ = exports(
    __name__,
    {
        "client": ("ControlClient",),
        "commands": (
            "ClearCommand",
            "Command",
            "ModeCommand",
            "PidCommand",
            "ReloadCommand",
            "RequestRecord",
            "SetCommand",
            "StopCommand",
            "TrajCommand",
        ),
        "protocol": (
            "COMMANDS",
            "MAX_CLIENTS",
            "MAX_LOGGED_REQUEST",
            "MAX_PENDING_REPLY_BYTES",
            "MAX_REQUEST_BYTES",
            "ControlError",
            "RefusedError",
        ),
        "requests": ("RequestValidator",),
        "server": ("ControlServer",),
    },
)

__all__ = [
    "COMMANDS",
    "MAX_CLIENTS",
    "MAX_LOGGED_REQUEST",
    "MAX_PENDING_REPLY_BYTES",
    "MAX_REQUEST_BYTES",
    "ClearCommand",
    "Command",
    "ControlClient",
    "ControlError",
    "ControlServer",
    "ModeCommand",
    "PidCommand",
    "RefusedError",
    "ReloadCommand",
    "RequestRecord",
    "RequestValidator",
    "SetCommand",
    "StopCommand",
    "TrajCommand",
]
