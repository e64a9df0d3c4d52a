"""What the loop receives from the socket (one dataclass a command, stamped with when it was
received) and what the `/commands` log records of each request."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

from smactl.loop.trajectory import Trajectory


@dataclass(frozen=True, slots=True)
class SetCommand:
    """Hold a strain setpoint (closed loop) or, for `open-loop`, a current."""

    actuator: str
    strain: float | None = None
    current_a: float | None = None
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class TrajCommand:
    """Follow `trajectory` from the period the loop applies it (tau = 0 then). `quantity`:
    what it is a reference of: "strain" (closed loop) or "current" (open loop)."""

    actuator: str
    trajectory: Trajectory
    quantity: Literal["strain", "current"] = "strain"
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class ModeCommand:
    """Switch the actuator's controller: "mpc", "pid" or "open-loop"."""

    actuator: str
    mode: str
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class PidCommand:
    """New PID gains for the actuator (any of `PID_GAINS`; the others kept), in force from the
    period the loop applies them at, bumplessly."""

    actuator: str
    gains: dict[str, float]
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class StopCommand:
    """Safe state (zero current, reference cleared) for one actuator or, `actuator=None`, all;
    `exit`: then shut the daemon down as on SIGTERM."""

    actuator: str | None = None
    exit: bool = False
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class ClearCommand:
    """Clear the actuator's latched fault (`smactl clear`), if its cause is gone; `reason` and
    the peer's `uid` (SO_PEERCRED) go into the log with it."""

    actuator: str
    reason: str = ""
    uid: int | None = None
    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


@dataclass(frozen=True, slots=True)
class ReloadCommand:
    """Reload the config file, as on SIGHUP."""

    id: int | str | None = None
    received: float = field(default_factory=time.monotonic)


Command = (
    SetCommand | TrajCommand | ModeCommand | PidCommand | StopCommand | ReloadCommand | ClearCommand
)


@dataclass(frozen=True, slots=True)
class RequestRecord:
    """One request as the server saw it, for the `/commands` log."""

    request: str
    accepted: bool
    reason: str | None
    id: int | str | None = None
    cmd: str | None = None

    def to_log(self, t: float) -> dict[str, Any]:
        """The `/commands` message (see `smactl.mcaplog.COMMAND`); an unknown id or cmd is left
        out."""
        msg: dict[str, Any] = {
            "t": t,
            "request": self.request,
            "accepted": self.accepted,
            "reason": self.reason,
        }
        if self.id is not None:
            msg["id"] = str(self.id)
        if self.cmd is not None:
            msg["cmd"] = self.cmd
        return msg
