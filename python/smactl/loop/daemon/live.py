"""The live view: the run's topics served over the Foxglove WebSocket protocol while it runs
(`[daemon] live = true`), for Foxglove's panels; foxglove-sdk, from the `live` extra, imported
only when the view is on.

Read-only: the server advertises no capability (clients cannot publish, set parameters or call
services). It listens on `live_host` (loopback by default; another address serves the run to
anyone who reaches it, without authentication). Each topic is served with the same JSON schema
and the same JSON bytes as the MCAP log (`smactl.mcaplog`), and `/events` also as `foxglove.Log`
on `/log`, for Foxglove's log panel. It observes the run's logger (`McapLogger.observers`): a
message costs one JSON encoding and a hand-over to the SDK's own thread, on the loop's thread,
only while a client is subscribed to its topic.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from smactl.mcaplog import encode_message, schema_for

#: `/events` levels as foxglove.Log levels.
_LEVELS = {"debug": "Debug", "info": "Info", "warning": "Warning", "error": "Error"}


class LiveError(RuntimeError):
    """The live view cannot start (the extra not installed, the port taken)."""


class LiveView:
    """A Foxglove WebSocket server on `host:port` serving what the run logs."""

    def __init__(self, host: str, port: int, name: str = "smactl") -> None:
        try:
            import foxglove
            from foxglove.channels import LogChannel
        except ImportError as err:
            raise LiveError(
                "[daemon] live = true needs foxglove-sdk: pip install 'smactl[live]'"
            ) from err
        self._fg = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, capabilities=[], context=self.context
            )
        except Exception as err:  # the SDK's own error type: a port in use, a bad address
            raise LiveError(f"live view on {host}:{port}: {err}") from err
        self.host, self.port = host, int(self.server.port)
        self._channels: dict[str, Any] = {}
        self._log = LogChannel("/log", context=self.context)

    def observe(self, topic: str, msg: Mapping[str, Any]) -> None:
        """One logged message (an observer of the run's logger)."""
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._channel(topic)
        now = time.time_ns()
        if channel.has_sinks():
            channel.log(encode_message(msg), log_time=now)
        if topic == "/events" and self._log.has_sinks():
            self._log.log(self._entry(msg, now), log_time=now)

    def _channel(self, topic: str) -> Any:
        import json

        schema = schema_for(topic) or {"type": "object"}
        return self._fg.Channel(
            topic,
            schema=self._fg.Schema(
                name=str(schema.get("title", topic)),
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            ),
            message_encoding="json",
            context=self.context,
        )

    def _entry(self, msg: Mapping[str, Any], now: int) -> Any:
        from foxglove.messages import Log, LogLevel, Timestamp

        level = getattr(LogLevel, _LEVELS.get(str(msg.get("level")), "Info"))
        who = msg.get("actuator") or "smactl"
        return Log(
            timestamp=Timestamp.from_epoch_secs(now / 1e9),
            level=level,
            message=f"{msg.get('code')}: {msg.get('message', '')}",
            name=str(who),
        )

    @property
    def url(self) -> str:
        """Where Foxglove connects (Open connection > Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def close(self) -> None:
        """Stops the server (clients see it go)."""
        self.server.stop()


def layout(actuators: Sequence[str]) -> str:
    """A Foxglove layout (JSON, foxglove-sdk's `layouts`) for the live view or a run's log:
    per actuator its strain against the setpoint, its current, its temperature estimate and its
    fault over time; the loop's lateness; the events in the log panel."""
    from foxglove import layouts as fl

    def plot(title: str, series: list[tuple[str, str]], unit: str) -> Any:
        paths = [fl.PlotSeries(value=v, label=label, enabled=True) for v, label in series]
        config = fl.PlotConfig(paths=paths, show_legend=True, y_axis_label=unit)
        return fl.SplitItem(content=fl.PlotPanel(title=title, config=config))

    def each(field: str, topic: str = "state") -> list[tuple[str, str]]:
        return [(f"/sma/{a}/{topic}.{field}", a) for a in actuators]

    strain = [
        s
        for a in actuators
        for s in (
            (f"/sma/{a}/state.strain", f"{a} strain"),
            (f"/sma/{a}/state.setpoint", f"{a} setpoint"),
        )
    ]
    faults = [fl.StateTransitionsSeries(value=f"/sma/{a}/state.fault", label=a) for a in actuators]
    left = fl.SplitContainer(
        direction="column",
        items=[
            plot("strain and setpoint", strain, "strain"),
            plot("current", each("command_a", "control"), "A"),
            plot("temperature estimate", each("temperature_c"), "C"),
        ],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=fl.StateTransitionsPanel(
                    title="fault", config=fl.StateTransitionsConfig(paths=faults)
                )
            ),
            plot("loop lateness", [("/loop.lateness_us", "lateness")], "us"),
            fl.SplitItem(
                proportion=2,
                content=fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/log")),
            ),
        ],
    )
    root = fl.SplitContainer(
        direction="row",
        items=[fl.SplitItem(proportion=2, content=left), fl.SplitItem(content=right)],
    )
    return str(fl.Layout(content=root).to_json())
