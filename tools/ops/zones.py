"""`swarmctl zone`: draw, clear and list the operators' no-go zones of a running swarm.

A zone is replicated like an event: `add` publishes revision 0 (or the next revision of a
cleared zone of that id), `clear` the next revision with status "cleared", both signed with
the operator's key when the config has one. Every robot then keeps out of it: zero target
density inside, plans around it, an exclusion fence on its autopilot.
"""

from __future__ import annotations

import time
from typing import Annotated, Any

import typer
from pydantic import ValidationError

from protocol import keys
from protocol.models import Zone
from tools.errors import UserError
from tools.ops import messages
from tools.ops.client import (
    ClientSettings,
    client_settings,
    fetch_zones,
    require_swarm,
    swarm_session,
)
from tools.ops.delivery import confirmation, deliver_replica, wait_for
from tools.ops.operate import check_inside, from_wgs84, parse_point, parse_points
from tools.ops.options import (
    DEFAULT_WAIT_S,
    ConfigOpt,
    ConnectOpt,
    NoWaitOpt,
    OperatorOpt,
    SwarmOpt,
    WaitSOpt,
    ZoneLonLatOpt,
    ZonePolygonOpt,
)

zone_app = typer.Typer(help="Draw, clear or list no-go zones.", no_args_is_help=True)


def parse_lonlat(texts: list[str], settings: ClientSettings) -> list[tuple[float, float]]:
    """`LON,LAT` vertices (GeoJSON order, WGS84 degrees) -> workspace units."""
    points = []
    for text in texts:
        lon, lat = parse_point(text, "--lonlat")
        points.append(from_wgs84(settings, lat, lon, "--lonlat"))
    return points


def _polygon(
    settings: ClientSettings, polygon: list[str] | None, lonlat: list[str] | None
) -> list[tuple[float, float]]:
    if (polygon is None) == (lonlat is None):
        raise UserError("give the vertices as --polygon X,Y X,Y X,Y (units) or --lonlat LON,LAT")
    if polygon is not None:
        vertices = [p for text in polygon for p in parse_points(text, "--polygon")]
        for vertex in vertices:
            check_inside(settings, vertex, "--polygon vertex")
    else:
        assert lonlat is not None
        vertices = parse_lonlat([c for text in lonlat for c in text.split()], settings)
    if len(vertices) > 1 and vertices[0] == vertices[-1]:
        vertices = vertices[:-1]
    return vertices


def _zone(**fields: object) -> Zone:
    try:
        return Zone.model_validate(fields)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise UserError(f"zone {where}: {first['msg']}") from None


@zone_app.command("add", context_settings={"allow_extra_args": True})
def zone_add(
    ctx: typer.Context,
    zone_id: Annotated[str, typer.Option("--id", help="The zone id.")],
    polygon: ZonePolygonOpt = None,
    lonlat: ZoneLonLatOpt = None,
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
) -> None:
    """Draw a no-go zone: every robot keeps out of it."""
    # `--polygon 0.1,0.1 0.3,0.1 0.2,0.3` leaves the later vertices as extra arguments.
    extra = [a for a in ctx.args if not a.startswith("-")]
    if ctx.args and len(extra) != len(ctx.args):
        raise UserError(f"unexpected argument {ctx.args[0]!r}")
    if polygon is not None:
        polygon = [*polygon, *extra]
    elif lonlat is not None:
        lonlat = [*lonlat, *extra]
    elif extra:
        raise UserError(f"unexpected argument {extra[0]!r}")
    settings = client_settings(config, swarm, connect, operator)
    try:
        keys.validate_id("zone", zone_id)
    except ValueError as err:
        raise UserError(f"--id: {err}") from None
    vertices = _polygon(settings, polygon, lonlat)
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        current = fetch_zones(session, settings.swarm).get(zone_id)
        if current is not None and current.status == "active":
            raise UserError(f"zone {zone_id!r} is active already; clear it first")
        zone = _zone(
            id=zone_id,
            polygon=tuple(vertices),
            status="active",
            operator=settings.operator,
            time=time.time(),
            revision=0 if current is None else current.revision + 1,
        )
        took = _deliver(session, settings, zone, wait_for(wait_s, no_wait))
    typer.echo(
        f"zone {zone_id} ({len(vertices)} vertices, rev {zone.revision}) sent to swarm "
        f"{settings.swarm}{confirmation(took)}"
    )


@zone_app.command("clear")
def zone_clear(
    zone_id: Annotated[str, typer.Option("--id", help="The zone to clear.")],
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
    wait_s: WaitSOpt = DEFAULT_WAIT_S,
    no_wait: NoWaitOpt = False,
) -> None:
    """Clear a no-go zone: the robots may go there again."""
    settings = client_settings(config, swarm, connect, operator)
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        known = fetch_zones(session, settings.swarm)
        current = known.get(zone_id)
        if current is None or current.status != "active":
            active = ", ".join(sorted(z for z, v in known.items() if v.status == "active"))
            raise UserError(f"no active zone {zone_id!r} (active: {active or 'none'})")
        data = current.model_dump()
        data.update(
            status="cleared",
            operator=settings.operator,
            time=time.time(),
            revision=current.revision + 1,
        )
        zone = _zone(**data)
        took = _deliver(session, settings, zone, wait_for(wait_s, no_wait))
    typer.echo(f"zone {zone_id} cleared (revision {zone.revision}){confirmation(took)}")


@zone_app.command("list")
def zone_list(
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    all_zones: Annotated[bool, typer.Option("--all", help="Cleared zones too.")] = False,
) -> None:
    """The zones the live robots hold (the winning revision of each)."""
    settings = client_settings(config, swarm, connect, None)
    with swarm_session(settings) as session:
        require_swarm(session, settings)
        known = fetch_zones(session, settings.swarm)
    shown = [z for _, z in sorted(known.items()) if all_zones or z.status == "active"]
    if not shown:
        typer.echo("no zones")
    for zone in shown:
        vertices = " ".join(f"{x:.4f},{y:.4f}" for x, y in zone.polygon)
        typer.echo(
            f"{zone.id:<16} {zone.status:<8} rev {zone.revision:<3} by {zone.operator}: {vertices}"
        )


def _wire(zone: Zone, settings: ClientSettings) -> bytes:
    try:
        return messages.to_wire(zone, settings.signer)
    except ValueError as err:
        raise UserError(str(err).splitlines()[0]) from None


def _deliver(
    session: Any, settings: ClientSettings, zone: Zone, wait_s: float | None
) -> float | None:
    return deliver_replica(
        session,
        keys.zone_key(settings.swarm, zone.id),
        _wire(zone, settings),
        zone,
        lambda timeout: fetch_zones(session, settings.swarm, timeout=timeout).get(zone.id),
        f"zone {zone.id} (revision {zone.revision})",
        wait_s,
    )


def register(app: typer.Typer) -> None:
    app.add_typer(zone_app, name="zone")


__all__ = ["register", "zone_add", "zone_app", "zone_clear", "zone_list"]
