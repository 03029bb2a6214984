"""`swarmctl peers` and `swarmctl watch`: what the live swarm says about itself."""

from __future__ import annotations

import time
from typing import Annotated

import typer

from tools.errors import UserError
from tools.ops.client import (
    client_settings,
    collect_states,
    fetch_commands,
    fetch_events,
    require_swarm,
    swarm_session,
)
from tools.ops.options import ConfigOpt, ConnectOpt, SwarmOpt


def peers(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    listen_s: Annotated[float, typer.Option("--listen", help="Seconds to listen.")] = 1.5,
) -> None:
    """A table of the live agents: role, position, age of the last state, loop health."""
    if listen_s <= 0:
        raise UserError(f"--listen must be > 0 s, got {listen_s}")
    settings = client_settings(config, swarm, connect, None)
    with swarm_session(settings) as session:
        tokens = require_swarm(session, settings)
        received = time.time()
        states = collect_states(session, settings.swarm, listen_s)
    # Through one endpoint a liveliness query may reach only the daemon behind it, while
    # the states of the whole swarm are routed to us: an agent is live if either says so.
    alive = sorted(set(tokens) | set(states))
    typer.echo(
        f"{'agent':<12} {'role':<11} {'x':>6} {'y':>6} {'age_s':>6} {'peers':>5} "
        f"{'metric':>9} {'overruns':>8} {'mode':<8} health"
    )
    for agent in alive:
        state = states.get(agent)
        if state is None:
            typer.echo(f"{agent:<12} {'?':<11} (token alive, no state heard)")
            continue
        health = "ok" if state.vehicle.healthy and state.vehicle.link else "UNHEALTHY"
        if state.vehicle.human_override:
            health += ",HUMAN"
        typer.echo(
            f"{agent:<12} {state.role:<11} {state.position[0]:6.3f} {state.position[1]:6.3f} "
            f"{max(0.0, received + listen_s - state.time):6.2f} {len(state.peers):5d} "
            f"{state.metric:9.3g} {state.loop.overruns:8d} {state.vehicle.mode:<8} {health}"
        )


def watch(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    count: Annotated[int, typer.Option(help="Refreshes before exiting (0 = until Ctrl-C).")] = 0,
    period: Annotated[float, typer.Option(help="Seconds between refreshes.")] = 1.0,
    foxglove: Annotated[
        bool, typer.Option("--foxglove", help="Stream to Foxglove's websocket instead of printing.")
    ] = False,
    foxglove_port: Annotated[int, typer.Option(help="With --foxglove: the port.")] = 8765,
) -> None:
    """A live view: agents, events, the active command and the swarm's ergodic metric."""
    if foxglove:
        from tools.ops.foxglove import foxglove as stream

        stream(config=config, swarm=swarm, connect=connect, port=foxglove_port)
        return
    settings = client_settings(config, swarm, connect, None)
    shown = 0
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        while count == 0 or shown < count:
            states = collect_states(session, settings.swarm, period)
            events = fetch_events(session, settings.swarm, timeout=1.0)
            commands = fetch_commands(session, settings.swarm, timeout=1.0)
            lines = [time.strftime("%H:%M:%S") + f"  swarm {settings.swarm}: {len(states)} agents"]
            for agent, state in sorted(states.items()):
                lines.append(
                    f"  {agent:<10} {state.role:<10} ({state.position[0]:.2f}, "
                    f"{state.position[1]:.2f}) counts {len(state.peers)} peers, metric "
                    f"{state.metric:.3g}, phi rev {state.phi_revision}, {state.vehicle.mode}"
                )
            for event in events.values():
                lines.append(
                    f"  event {event.id}: {event.kind} {event.status} at "
                    f"({event.position[0]:.2f}, {event.position[1]:.2f}) "
                    f"rev {event.revision}"
                )
            for command in commands.values():
                lines.append(
                    f"  command {command.id} from {command.operator}: {command.action}"
                    f" ({len(command.regions)} regions)"
                )
            if states:
                mean = sum(s.metric for s in states.values()) / len(states)
                lines.append(f"  mean ergodic metric of the agents' views: {mean:.4g}")
            typer.echo("\n".join(lines))
            shown += 1


__all__ = ["peers", "watch"]
