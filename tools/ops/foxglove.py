"""`swarmctl foxglove`: the live swarm in Foxglove, bridged from Zenoh to a Foxglove WebSocket.

What every robot publishes (its state, its c_k) and the swarm's events and operator commands
go out as JSON channels with the protocol models' JSON Schemas, one set per agent
(`/<agent>/state`, `/<agent>/ck`, `/<agent>/location` as `foxglove.LocationFix` when the
robot knows its WGS84 position), plus `/swarm/event` and `/swarm/command`. Open Foxglove,
connect to ws://HOST:PORT. Needs the optional `foxglove-sdk` package.

A robot can also stream its own recorder channels (inputs, outputs, timings) live: see
`swarmd.recorder.LiveRecorder`.
"""

from __future__ import annotations

import importlib
import json
import time
from collections.abc import Callable
from typing import Annotated, Any

import typer

from protocol import codec, keys
from protocol.models import AgentState, CkUpdate, Event, OperatorCommand
from protocol.signed import unwrap
from swarmd.recorder import LOCATION_FIX_SCHEMA, location_fix
from tools.errors import UserError
from tools.ops.options import ConfigOpt, SwarmOpt


def _foxglove() -> Any:
    try:
        return importlib.import_module("foxglove")
    except ImportError:
        raise UserError("the live view needs foxglove-sdk: pip install foxglove-sdk") from None


class FoxgloveBridge:
    """Foxglove channels for what the swarm publishes, made as agents appear."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765) -> None:
        self.fox = _foxglove()
        self.context = self.fox.Context()
        self.server = self.fox.start_server(
            name="swarmctl", host=host, port=port, context=self.context
        )
        self._channels: dict[str, Any] = {}
        self.messages = 0

    @property
    def port(self) -> int:
        return int(self.server.port)

    def channel(self, topic: str, name: str, schema: dict[str, Any]) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self.fox.Channel(
                topic,
                schema=self.fox.Schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                ),
                message_encoding="json",
                context=self.context,
            )
        return channel

    def _log(self, topic: str, name: str, schema: dict[str, Any], data: bytes) -> None:
        self.channel(topic, name, schema).log(data, log_time=time.time_ns())
        self.messages += 1

    def state(self, state: AgentState) -> None:
        self._log(
            f"/{state.agent}/state",
            "swarmd.AgentState",
            AgentState.model_json_schema(),
            state.model_dump_json().encode(),
        )
        fix = location_fix(state.lat, state.lon, state.heading, state.time, state.agent)
        if fix is not None:
            self._log(
                f"/{state.agent}/location",
                "foxglove.LocationFix",
                LOCATION_FIX_SCHEMA,
                json.dumps(fix).encode(),
            )

    def ck(self, update: CkUpdate) -> None:
        self._log(
            f"/{update.agent}/ck",
            "swarmd.CkUpdate",
            CkUpdate.model_json_schema(),
            update.model_dump_json().encode(),
        )

    def event(self, event: Event) -> None:
        self._log(
            "/swarm/event",
            "swarmd.Event",
            Event.model_json_schema(),
            event.model_dump_json().encode(),
        )

    def command(self, command: OperatorCommand) -> None:
        self._log(
            "/swarm/command",
            "swarmd.OperatorCommand",
            OperatorCommand.model_json_schema(),
            command.model_dump_json().encode(),
        )

    def stop(self) -> None:
        self.server.stop()


def bridge(
    session: Any, swarm: str, target: FoxgloveBridge, keep_going: Callable[[], bool]
) -> None:
    """Forward the swarm's publications to `target` until `keep_going()` is False."""
    import zenoh

    routes: list[tuple[str, type, Callable[[Any], None]]] = [
        (keys.all_state(swarm), AgentState, target.state),
        (keys.all_ck(swarm), CkUpdate, target.ck),
        (keys.all_events(swarm), Event, target.event),
        (keys.all_commands(swarm), OperatorCommand, target.command),
    ]
    subscribers = [
        (session.declare_subscriber(key, zenoh.handlers.RingChannel(1024)), kind, handle)
        for key, kind, handle in routes
    ]
    try:
        while keep_going():
            idle = True
            for subscriber, kind, handle in subscribers:
                for _ in range(256):
                    sample = subscriber.try_recv()
                    if sample is None:
                        break
                    idle = False
                    try:
                        handle(codec.decode(unwrap(sample.payload.to_bytes()), kind))
                    except codec.DecodeError:
                        continue
            if idle:
                time.sleep(0.02)
    finally:
        for subscriber, _, _ in subscribers:
            subscriber.undeclare()


def foxglove(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: Annotated[
        list[str] | None, typer.Option("--connect", help="A Zenoh endpoint (repeat).")
    ] = None,
    host: Annotated[str, typer.Option(help="Address the WebSocket listens on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="WebSocket port (0: any free one).")] = 8765,
    seconds: Annotated[float, typer.Option(help="Stop after this long (0: until Ctrl-C).")] = 0.0,
) -> None:
    """Stream the live swarm to Foxglove (connect Foxglove to ws://HOST:PORT)."""
    from tools.ops.client import client_settings, require_swarm, swarm_session

    settings = client_settings(config, swarm, connect, None)
    target = FoxgloveBridge(host, port)
    deadline = time.monotonic() + seconds if seconds > 0 else None
    typer.echo(f"Foxglove: connect to ws://{host}:{target.port}; Ctrl-C to stop")
    try:
        with swarm_session(settings) as session:
            require_swarm(session, settings)
            bridge(
                session,
                settings.swarm,
                target,
                lambda: deadline is None or time.monotonic() < deadline,
            )
    except KeyboardInterrupt:
        pass
    finally:
        target.stop()
    typer.echo(f"forwarded {target.messages} messages")
