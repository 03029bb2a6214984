"""`swarmctl` commands against a running swarm: events, operator regions, peers, watch."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Annotated, Any, Literal

import typer

from protocol import keys, limits
from protocol.models import Event, OperatorCommand, Region
from swarmd.bus import close_session
from tools.errors import UserError
from tools.ops import messages
from tools.ops.client import (
    ClientSettings,
    client_settings,
    collect_states,
    fetch_commands,
    fetch_events,
    publish,
    require_swarm,
    swarm_session,
)
from tools.ops.options import (
    AtOpt,
    ConfigOpt,
    ConnectOpt,
    EventIdOpt,
    LatOpt,
    LonOpt,
    OperatorOpt,
    SigmaOpt,
    SwarmOpt,
)
from tools.zenoh_session import open_zenoh

event_app = typer.Typer(
    help="Report, convert or clear an easter egg (EE) or disabling device (DD).",
    no_args_is_help=True,
)
command_app = typer.Typer(
    help="Send or clear the operator's coverage regions.", no_args_is_help=True
)


def parse_point(text: str, what: str) -> tuple[float, float]:
    parts = text.replace(" ", "").split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise UserError(f"{what}: expected X,Y, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UserError(f"{what}: coordinates must be finite, got {text!r}")
    return (x, y)


def parse_points(text: str, what: str) -> list[tuple[float, float]]:
    chunks = [c for c in text.replace(";", " ").split() if c]
    if not chunks:
        raise UserError(f"{what}: no points given")
    return [parse_point(c, what) for c in chunks]


def check_inside(settings: ClientSettings, point: tuple[float, float], what: str) -> None:
    if not settings.workspace.contains(point):
        l1, l2 = settings.workspace.lengths
        raise UserError(
            f"{what} ({point[0]:g}, {point[1]:g}) lies outside the workspace "
            f"[0, {l1:g}] x [0, {l2:g}]"
        )


def from_wgs84(settings: ClientSettings, lat: float, lon: float, what: str) -> tuple[float, float]:
    if settings.frame is None:
        raise UserError(
            f"{what}: latitude/longitude need a --config whose [workspace] gives "
            "sw_lat, sw_lon, ne_lat, ne_lon"
        )
    try:
        east, north = settings.frame.to_en(lat, lon)
    except ValueError as err:
        raise UserError(f"{what}: {err}") from None
    point = settings.workspace.to_units((east, north))
    check_inside(settings, point, what)
    return point


def _settings(
    config: Path | None, swarm: str | None, connect: list[str] | None, operator: str | None = None
) -> ClientSettings:
    return client_settings(config, swarm, connect, operator)


def _report(
    kind: Literal["ee", "dd"],
    at: str | None,
    lat: float | None,
    lon: float | None,
    sigma: float,
    weight: float,
    event_id: str | None,
    config: Path | None,
    swarm: str | None,
    connect: list[str] | None,
    operator: str | None,
) -> None:
    settings = _settings(config, swarm, connect, operator)
    if (at is None) == (lat is None or lon is None):
        raise UserError("give the position as --at X,Y (workspace units) or --lat and --lon")
    if at is not None:
        position = parse_point(at, "--at")
        check_inside(settings, position, "--at")
    else:
        assert lat is not None and lon is not None
        position = from_wgs84(settings, lat, lon, "--lat/--lon")
    if not (limits.MIN_VARIANCE <= sigma <= limits.MAX_VARIANCE):
        raise UserError(
            f"--sigma must be a variance in [{limits.MIN_VARIANCE:g}, {limits.MAX_VARIANCE:g}], "
            f"got {sigma}"
        )
    if not (limits.MIN_WEIGHT <= weight <= limits.MAX_WEIGHT):
        raise UserError(
            f"--weight must be in [{limits.MIN_WEIGHT:g}, {limits.MAX_WEIGHT:g}], got {weight}"
        )
    event_id = event_id or messages.default_event_id(kind, time.time_ns())
    try:
        event = messages.new_event(
            event_id, kind, position, sigma, weight, settings.operator, time.time()
        )
    except ValueError as err:
        raise UserError(str(err).splitlines()[0]) from None
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        known = fetch_events(session, settings.swarm)
        if event_id in known:
            raise UserError(
                f"event {event_id!r} exists already; use 'event convert' or 'event clear'"
            )
        publish(
            session,
            keys.event_key(settings.swarm, event_id),
            messages.to_wire(event, settings.signer),
        )
    typer.echo(
        f"{kind} {event_id} at ({position[0]:.4f}, {position[1]:.4f}) sent to swarm "
        f"{settings.swarm}"
    )


@event_app.command("ee")
def event_ee(
    at: AtOpt = None,
    lat: LatOpt = None,
    lon: LonOpt = None,
    sigma: SigmaOpt = 0.01,
    weight: Annotated[float, typer.Option(help="Relative weight among EEs.")] = 1.0,
    event_id: EventIdOpt = None,
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Report an easter egg: the swarm is drawn to it."""
    _report("ee", at, lat, lon, sigma, weight, event_id, config, swarm, connect, operator)


@event_app.command("dd")
def event_dd(
    at: AtOpt = None,
    lat: LatOpt = None,
    lon: LonOpt = None,
    sigma: SigmaOpt = 0.01,
    weight: Annotated[float, typer.Option(help="Relative weight among DDs.")] = 1.0,
    event_id: EventIdOpt = None,
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Report a disabling device: explorers avoid it, dd_blockers go to it."""
    _report("dd", at, lat, lon, sigma, weight, event_id, config, swarm, connect, operator)


def _revise(
    event_id: str,
    config: Path | None,
    swarm: str | None,
    connect: list[str] | None,
    operator: str | None,
    **update: Any,
) -> Event:
    settings = _settings(config, swarm, connect, operator)
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        known = fetch_events(session, settings.swarm)
        current = known.get(event_id)
        if current is None:
            listing = ", ".join(sorted(known)) or "none"
            raise UserError(f"unknown event id {event_id!r} (known: {listing})")
        revised = messages.revised_event(current, settings.operator, time.time(), **update)
        publish(
            session,
            keys.event_key(settings.swarm, event_id),
            messages.to_wire(revised, settings.signer),
        )
    return revised


@event_app.command("clear")
def event_clear(
    event_id: Annotated[str, typer.Argument(help="The event to clear.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Clear an event: it no longer shapes anyone's target."""
    revised = _revise(event_id, config, swarm, connect, operator, status="cleared")
    typer.echo(f"{event_id} cleared (revision {revised.revision})")


@event_app.command("convert")
def event_convert(
    event_id: Annotated[str, typer.Argument(help="The event to convert.")],
    to: Annotated[str, typer.Option("--to", help="ee or dd.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Change an event's kind, e.g. an EE that turns out to be a DD."""
    if to not in ("ee", "dd"):
        raise UserError(f"--to must be ee or dd, got {to!r}")
    revised = _revise(event_id, config, swarm, connect, operator, kind=to, status="active")
    typer.echo(f"{event_id} is now {to} (revision {revised.revision})")


def regions_from_geojson(settings: ClientSettings, path: Path) -> list[Region]:
    try:
        document = json.loads(path.read_text())
    except OSError as err:
        raise UserError(f"cannot read {path}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise UserError(f"{path}: not valid JSON: {err.msg} at line {err.lineno}") from None
    geometries: list[dict[str, Any]] = []

    def collect(node: Any) -> None:
        if not isinstance(node, dict):
            return
        kind = node.get("type")
        if kind == "FeatureCollection":
            for feature in node.get("features", []):
                collect(feature)
        elif kind == "Feature":
            collect(node.get("geometry"))
        elif kind == "GeometryCollection":
            for geometry in node.get("geometries", []):
                collect(geometry)
        elif kind in ("Point", "MultiPoint", "Polygon", "MultiPolygon"):
            geometries.append(node)

    collect(document)
    if not geometries:
        raise UserError(f"{path}: no Point, MultiPoint, Polygon or MultiPolygon found")

    def convert(pair: Any) -> tuple[float, float]:
        if not (isinstance(pair, list) and len(pair) >= 2):
            raise UserError(f"{path}: a position must be [lon, lat], got {pair!r}")
        return from_wgs84(settings, float(pair[1]), float(pair[0]), str(path))

    regions: list[Region] = []
    points: list[tuple[float, float]] = []
    for geometry in geometries:
        coords: Any = geometry.get("coordinates") or []
        kind = geometry["type"]
        if kind == "Point":
            points.append(convert(coords))
        elif kind == "MultiPoint":
            points.extend(convert(c) for c in coords)
        else:
            polygons = [coords] if kind == "Polygon" else coords
            for polygon in polygons:
                ring = [convert(c) for c in polygon[0]]  # outer ring; holes are not supported
                if len(ring) > 1 and ring[0] == ring[-1]:
                    ring = ring[:-1]
                regions.append(region(polygon=ring))
    if points:
        regions.append(region(points=points))
    return regions


def region(
    points: list[tuple[float, float]] | None = None,
    polygon: list[tuple[float, float]] | None = None,
) -> Region:
    try:
        return Region(
            points=tuple(points) if points else None, polygon=tuple(polygon) if polygon else None
        )
    except ValueError as err:
        raise UserError(str(err).splitlines()[-1].strip()) from None


def _send_command(
    settings: ClientSettings,
    action: Literal["set", "clear"],
    regions: list[Region],
    weight: float,
    command_id: str | None,
) -> OperatorCommand:
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        latest = fetch_commands(session, settings.swarm).get(settings.operator)
        command = messages.next_command(
            settings.operator, latest, action, regions, weight, time.time(), command_id
        )
        publish(
            session,
            keys.command_key(settings.swarm, settings.operator),
            messages.to_wire(command, settings.signer),
        )
    return command


@command_app.command("region")
def command_region(
    points: Annotated[str | None, typer.Option(help="'X,Y X,Y ...' in workspace units.")] = None,
    polygon: Annotated[
        list[str] | None,
        typer.Option(help="'X,Y X,Y X,Y ...' vertices in workspace units (repeat for several)."),
    ] = None,
    file: Annotated[Path | None, typer.Option("--file", help="A GeoJSON file (WGS84).")] = None,
    weight: Annotated[float, typer.Option(help="Weight of these regions.")] = 1.0,
    command_id: Annotated[str | None, typer.Option("--id", help="The command id.")] = None,
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Ask the swarm to cover these regions (replaces your previous regions)."""
    settings = _settings(config, swarm, connect, operator)
    if not (limits.MIN_WEIGHT <= weight <= limits.MAX_WEIGHT):
        raise UserError(
            f"--weight must be in [{limits.MIN_WEIGHT:g}, {limits.MAX_WEIGHT:g}], got {weight}"
        )
    regions: list[Region] = []
    if points:
        pts = parse_points(points, "--points")
        for p in pts:
            check_inside(settings, p, "--points")
        regions.append(region(points=pts))
    for text in polygon or []:
        vertices = parse_points(text, "--polygon")
        if len(vertices) < 3:
            raise UserError(f"--polygon needs at least 3 vertices, got {len(vertices)}")
        for v in vertices:
            check_inside(settings, v, "--polygon")
        regions.append(region(polygon=vertices))
    if file is not None:
        regions.extend(regions_from_geojson(settings, file))
    if not regions:
        raise UserError("give --points, --polygon or --file")
    command = _send_command(settings, "set", regions, weight, command_id)
    typer.echo(f"command {command.id} ({len(regions)} regions) sent to swarm {settings.swarm}")


@command_app.command("clear")
def command_clear(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Clear your regions: the swarm returns to its events-only task."""
    settings = _settings(config, swarm, connect, operator)
    command = _send_command(settings, "clear", [], 1.0, None)
    typer.echo(f"{settings.operator}'s regions cleared (revision {command.revision})")


def peers(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    listen_s: Annotated[float, typer.Option("--listen", help="Seconds to listen.")] = 1.5,
) -> None:
    """A table of the live agents: role, position, age of the last state, loop health."""
    if listen_s <= 0:
        raise UserError(f"--listen must be > 0 s, got {listen_s}")
    settings = _settings(config, swarm, connect)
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
    settings = _settings(config, swarm, connect)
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


def resume(
    agent: Annotated[str, typer.Argument(help="The agent whose vehicle may drive again.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    hold: Annotated[bool, typer.Option("--hold", help="Ask it to hold instead.")] = False,
) -> None:
    """Let an agent drive again after a human took its vehicle over (or ask it to hold)."""
    settings = _settings(config, swarm, connect, operator)
    try:
        keys.validate_id("agent", agent)
    except ValueError as err:
        raise UserError(str(err)) from None
    request = messages.control_request(
        settings.operator, agent, "hold" if hold else "resume", time.time()
    )
    with swarm_session(settings) as session:
        alive = require_swarm(session, settings)
        if agent not in alive:
            raise UserError(f"agent {agent!r} is not live (live: {', '.join(alive)})")
        replies = list(
            session.get(
                keys.control_key(settings.swarm, agent),
                payload=messages.to_wire(request, settings.signer),
                timeout=3.0,
            )
        )
    answers = [r.ok.payload.to_bytes().decode(errors="replace") for r in replies if r.ok]
    if not answers:
        raise UserError(f"agent {agent!r} did not answer")
    if answers[0].startswith("error"):
        raise UserError(f"{agent}: {answers[0]}")
    typer.echo(f"{agent}: {answers[0]}")


def router(
    listen: Annotated[list[str], typer.Option(help="Endpoints to listen on (repeat).")],
    tls_ca: Annotated[Path | None, typer.Option(help="CA certificate for mutual TLS.")] = None,
    tls_cert: Annotated[Path | None, typer.Option(help="This router's certificate.")] = None,
    tls_key: Annotated[Path | None, typer.Option(help="This router's private key.")] = None,
) -> None:
    """Run a Zenoh router (for LTE or large deployments) until Ctrl-C."""
    import zenoh

    from swarmd.bus import merge_config

    data: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": 1000, "keep_alive": 4}}},
    }
    if tls_ca or tls_cert or tls_key:
        if not (tls_ca and tls_cert and tls_key):
            raise UserError("TLS needs --tls-ca, --tls-cert and --tls-key together")
        from swarmd.security import tls_config

        try:
            merge_config(data, tls_config(tls_ca, tls_cert, tls_key))
        except OSError as err:
            raise UserError(str(err)) from None
    try:
        session = open_zenoh(data)
    except zenoh.ZError as err:
        raise UserError(f"cannot start the router: {err}".splitlines()[0]) from None
    try:
        typer.echo(f"router listening on {', '.join(listen)}; Ctrl-C to stop")
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        close_session(session)


def register(app: typer.Typer) -> None:
    app.add_typer(event_app, name="event")
    app.add_typer(command_app, name="command")
    app.command("peers")(peers)
    app.command("watch")(watch)
    app.command("resume")(resume)
    app.command("router")(router)
