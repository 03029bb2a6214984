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
    fetch_commands,
    fetch_events,
    require_swarm,
    swarm_session,
)
from tools.ops.delivery import confirmation, deliver_replica, wait_for
from tools.ops.options import (
    DEFAULT_WAIT_S,
    AtOpt,
    ConfigOpt,
    ConnectOpt,
    EventIdOpt,
    LatOpt,
    LonOpt,
    NoWaitOpt,
    OperatorOpt,
    SigmaOpt,
    SwarmOpt,
    WaitSOpt,
    WeightOpt,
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
    wait_s: float | None,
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
        took = _deliver_event(session, settings, event, wait_s)
    typer.echo(
        f"{kind} {event_id} at ({position[0]:.4f}, {position[1]:.4f}) sent to swarm "
        f"{settings.swarm}{confirmation(took)}"
    )


def _deliver_event(
    session: Any, settings: ClientSettings, event: Event, wait_s: float | None
) -> float | None:
    return deliver_replica(
        session,
        keys.event_key(settings.swarm, event.id),
        messages.to_wire(event, settings.signer),
        event,
        lambda timeout: fetch_events(session, settings.swarm, timeout=timeout).get(event.id),
        f"event {event.id}",
        wait_s,
    )


def _event_command(kind: Literal["ee", "dd"], summary: str) -> None:
    """Register `swarmctl event <kind>`: `event ee` and `event dd` take the same options and
    differ only in the kind they report."""

    def report(
        at: AtOpt = None,
        lat: LatOpt = None,
        lon: LonOpt = None,
        sigma: SigmaOpt = 0.01,
        weight: WeightOpt = 1.0,
        event_id: EventIdOpt = None,
        config: ConfigOpt = None,
        swarm: SwarmOpt = None,
        connect: ConnectOpt = None,
        operator: OperatorOpt = None,
        wait_s: WaitSOpt = DEFAULT_WAIT_S,
        no_wait: NoWaitOpt = False,
    ) -> None:
        _report(
            kind,
            at,
            lat,
            lon,
            sigma,
            weight,
            event_id,
            config,
            swarm,
            connect,
            operator,
            wait_for(wait_s, no_wait),
        )

    report.__name__ = f"event_{kind}"
    report.__doc__ = summary
    event_app.command(kind)(report)


_event_command("ee", "Report an easter egg: the swarm is drawn to it.")
_event_command("dd", "Report a disabling device: explorers avoid it, dd_blockers go to it.")


def _revise(
    event_id: str,
    config: Path | None,
    swarm: str | None,
    connect: list[str] | None,
    operator: str | None,
    wait_s: float | None,
    **update: Any,
) -> tuple[Event, float | None]:
    settings = _settings(config, swarm, connect, operator)
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        known = fetch_events(session, settings.swarm)
        current = known.get(event_id)
        if current is None:
            listing = ", ".join(sorted(known)) or "none"
            raise UserError(f"unknown event id {event_id!r} (known: {listing})")
        revised = messages.revised_event(current, settings.operator, time.time(), **update)
        took = _deliver_event(session, settings, revised, wait_s)
    return revised, took


@event_app.command("clear")
def event_clear(
    event_id: Annotated[str, typer.Argument(help="The event to clear.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
) -> None:
    """Clear an event: it no longer shapes anyone's target."""
    revised, took = _revise(
        event_id, config, swarm, connect, operator, wait_for(wait_s, no_wait), status="cleared"
    )
    typer.echo(f"{event_id} cleared (revision {revised.revision}){confirmation(took)}")


@event_app.command("convert")
def event_convert(
    event_id: Annotated[str, typer.Argument(help="The event to convert.")],
    to: Annotated[str, typer.Option("--to", help="ee or dd.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
) -> None:
    """Change an event's kind, e.g. an EE that turns out to be a DD."""
    if to not in ("ee", "dd"):
        raise UserError(f"--to must be ee or dd, got {to!r}")
    revised, took = _revise(
        event_id,
        config,
        swarm,
        connect,
        operator,
        wait_for(wait_s, no_wait),
        kind=to,
        status="active",
    )
    typer.echo(f"{event_id} is now {to} (revision {revised.revision}){confirmation(took)}")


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
    wait_s: float | None,
) -> tuple[OperatorCommand, float | None]:
    what = f"{settings.operator}'s command"
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        latest = fetch_commands(session, settings.swarm).get(settings.operator)
        command = messages.next_command(
            settings.operator, latest, action, regions, weight, time.time(), command_id
        )
        took = deliver_replica(
            session,
            keys.command_key(settings.swarm, settings.operator),
            messages.to_wire(command, settings.signer),
            command,
            lambda timeout: fetch_commands(session, settings.swarm, timeout).get(settings.operator),
            f"{what} {command.id} (revision {command.revision})",
            wait_s,
        )
    return command, took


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
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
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
    command, took = _send_command(
        settings, "set", regions, weight, command_id, wait_for(wait_s, no_wait)
    )
    typer.echo(
        f"command {command.id} ({len(regions)} regions) sent to swarm {settings.swarm}"
        f"{confirmation(took)}"
    )


@command_app.command("clear")
def command_clear(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
) -> None:
    """Clear your regions: the swarm returns to its events-only task."""
    settings = _settings(config, swarm, connect, operator)
    command, took = _send_command(settings, "clear", [], 1.0, None, wait_for(wait_s, no_wait))
    typer.echo(
        f"{settings.operator}'s regions cleared (revision {command.revision}){confirmation(took)}"
    )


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
    from tools.ops.view import peers, watch

    app.add_typer(event_app, name="event")
    app.add_typer(command_app, name="command")
    app.command("peers")(peers)
    app.command("watch")(watch)
    app.command("resume")(resume)
    app.command("router")(router)
