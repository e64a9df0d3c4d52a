"""What a request means: its schema (pydantic, strict: unknown keys and non-finite numbers
refused) and its check against the config (a known actuator, a setpoint or trajectory inside
the configured range, a known mode, PID gains the core's PID settings accept), giving the
`Command` the loop applies."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError

from smactl import _core
from smactl.config.modes import MODES
from smactl.config.schema import Config
from smactl.loop.control.commands import (
    ClearCommand,
    Command,
    ModeCommand,
    PidCommand,
    ReloadCommand,
    SetCommand,
    StopCommand,
    TrajCommand,
)
from smactl.loop.control.protocol import COMMANDS, MAX_REASON_CHARS, PID_GAINS, RefusalError
from smactl.loop.trajectory import TrajectoryError, parse_trajectory

Num = Annotated[float, Strict()]
Id = int | Annotated[str, Field(max_length=64)] | None


class _Req(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    id: Id = None
    actuator: str | None = None


class _SetReq(_Req):
    cmd: Literal["set"]
    strain: Num | None = None
    current_a: Num | None = None


class _ModeReq(_Req):
    cmd: Literal["mode"]
    mode: str


class _PidReq(_Req):
    cmd: Literal["pid"]
    kp: Num | None = None
    ti: Num | None = None
    td: Num | None = None
    n_filter: Num | None = None
    tt: Num | None = None


class _StopReq(_Req):
    cmd: Literal["stop"]
    exit: Annotated[bool, Strict()] = False


class _ClearReq(_Req):
    cmd: Literal["clear"]
    reason: Annotated[str, Strict(), Field(max_length=MAX_REASON_CHARS)] = ""


class _TrajReq(_Req):
    quantity: Literal["strain", "current"] = "strain"


class _BareReq(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: Id = None
    cmd: Literal["status", "reload"]


def _why(err: ValidationError) -> str:
    parts = []
    for e in err.errors(include_url=False):
        key = ".".join(str(x) for x in e["loc"]) or "request"
        if e["type"] == "extra_forbidden":
            parts.append(f"{key}: unknown key")
        elif e["type"] == "missing":
            parts.append(f"{key}: required")
        else:
            got = e.get("input")
            parts.append(f"{key}: {e['msg'].removeprefix('Value error, ')} (got {got!r})")
    return "; ".join(parts)


def _validate(model: type[BaseModel], obj: Mapping[str, Any]) -> Any:
    try:
        return model.model_validate(obj)
    except ValidationError as err:
        raise RefusalError(_why(err)) from err


def _fmt(x: float) -> str:
    return f"{x:g}"


class RequestValidator:
    """Turns one decoded request into a `Command` (or raises `RefusalError` with the reason),
    against a config. Shared by the server; usable alone (tests, an in-process loop)."""

    def __init__(self, config: Config) -> None:
        self.config = config

    def _actuator(self, name: str | None) -> Any:
        names = self.config.actuator_names()
        if name is None:
            if len(names) == 1:
                return self.config.actuator[0]
            raise RefusalError(
                f"actuator: required when several are configured ({', '.join(names) or 'none'})"
            )
        act = self.config.get_actuator(name)
        if act is None:
            raise RefusalError(
                f"actuator: unknown actuator {name!r} (configured: {', '.join(names)})"
            )
        return act

    def command(self, obj: Mapping[str, Any], uid: int | None = None) -> Command | None:
        """The command for `obj`, or None for `status` (answered by the server); `uid`: the
        peer's, for the commands that record who sent them."""
        cmd = obj.get("cmd")
        if cmd not in COMMANDS:
            raise RefusalError(f"cmd: unknown command {cmd!r} (known: {', '.join(COMMANDS)})")
        if cmd == "set":
            r = _validate(_SetReq, obj)
            act = self._actuator(r.actuator)
            if (r.strain is None) == (r.current_a is None):
                raise RefusalError("set: give exactly one of strain and current_a")
            if r.strain is not None and not act.strain_in_range(r.strain):
                raise RefusalError(
                    f"strain: {_fmt(r.strain)} is outside the configured range "
                    f"[{_fmt(act.strain_min)}, {_fmt(act.strain_max)}] of {act.name!r}"
                )
            if r.current_a is not None and not act.current_in_range(r.current_a):
                low, high = act.limits()
                unit = act.limit_unit()
                raise RefusalError(
                    f"current_a: {_fmt(r.current_a)} {unit} is outside the configured range "
                    f"[{_fmt(low)}, {_fmt(high)}] {unit} of {act.name!r}"
                )
            return SetCommand(act.name, r.strain, r.current_a, r.id)
        if cmd == "traj":
            return self._traj(obj)
        if cmd == "mode":
            r = _validate(_ModeReq, obj)
            act = self._actuator(r.actuator)
            if r.mode not in MODES:
                raise RefusalError(f"mode: unknown mode {r.mode!r} (known: {', '.join(MODES)})")
            return ModeCommand(act.name, r.mode, r.id)
        if cmd == "pid":
            return self._pid(obj)
        if cmd == "clear":
            r = _validate(_ClearReq, obj)
            return ClearCommand(self._actuator(r.actuator).name, r.reason, uid, r.id)
        if cmd == "stop":
            r = _validate(_StopReq, obj)
            name = None if r.actuator is None else self._actuator(r.actuator).name
            return StopCommand(name, r.exit, r.id)
        r = _validate(_BareReq, obj)
        return ReloadCommand(r.id) if cmd == "reload" else None

    def _pid(self, obj: Mapping[str, Any]) -> PidCommand:
        """New PID gains: at least one, each one the core's PID settings accept (checked by
        the core itself: its message names the gain and the value). Each gain's check does not
        depend on the others', so checking them over the defaults checks them over whatever
        gains the loop runs by then."""
        r = _validate(_PidReq, obj)
        act = self._actuator(r.actuator)
        gains = {k: float(v) for k in PID_GAINS if (v := getattr(r, k)) is not None}
        if not gains:
            raise RefusalError(f"pid: give at least one gain ({', '.join(PID_GAINS)})")
        try:
            _core.Pid(dict(gains))
        except _core.SmactlError as err:
            raise RefusalError(str(err).removeprefix("invalid input: ")) from err
        return PidCommand(act.name, gains, r.id)

    def _traj(self, obj: Mapping[str, Any]) -> TrajCommand:
        common = {k: obj[k] for k in ("id", "actuator", "quantity") if k in obj}
        rest = {k: v for k, v in obj.items() if k not in common and k != "cmd"}
        r = _validate(_TrajReq, common)
        act = self._actuator(r.actuator)
        try:
            traj = parse_trajectory(rest)
        except TrajectoryError as err:
            raise RefusalError(str(err)) from err
        lo, hi = traj.bounds()
        if r.quantity == "strain":
            inside, unit, low, high = act.strain_in_range, "", act.strain_min, act.strain_max
        else:
            low, high = act.limits()
            inside, unit = act.current_in_range, f" {act.limit_unit()}"
        if not (inside(lo) and inside(hi)):
            # A table the daemon read from a file gets no values back: the client may not be
            # allowed to read that file (its extremes would leak it).
            span = "goes" if "path" in rest else f"spans [{_fmt(lo)}, {_fmt(hi)}]{unit},"
            raise RefusalError(
                f"traj: its {r.quantity} {span} outside the configured range "
                f"[{_fmt(low)}, {_fmt(high)}]{unit} of {act.name!r}"
            )
        return TrajCommand(act.name, traj, r.quantity, r.id)
