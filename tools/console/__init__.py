"""`swarmctl console`: a web page to watch and steer a swarm from a browser or a tablet.

The console joins the swarm through its own Zenoh session (`tools.console.state.SwarmView`)
and serves a page (`tools.console.server`, standard library only; the page is vanilla
JavaScript on a canvas, shipped in `static/`) that shows the agents, their trails, roles and
health, the events, the operators' regions and the target and coverage heat maps live, and
lets the operator shade or outline a region, preview it, send it, clear it, and place drill
EEs and DDs. `register(app)` mounts the command on `swarmctl`; `python -m tools.console` runs
it on its own.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
import tomllib
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from tools.errors import UserError
from tools.ops.options import ConfigOpt, ConnectOpt, OperatorOpt, SwarmOpt

__all__ = ["console", "main", "register"]


def _roles(config: Path | None) -> dict[str, object] | None:
    """The config's [roles] table on top of the built-in roles (None: the built-ins)."""
    from agents.roles import roles_from_table

    path = config or (
        Path(os.environ["SWARMCTL_CONFIG"]) if "SWARMCTL_CONFIG" in os.environ else None
    )
    if path is None:
        return None
    try:
        table = tomllib.loads(path.read_text()).get("roles", {})
        return dict(roles_from_table(table))
    except (OSError, tomllib.TOMLDecodeError):
        return None  # client_settings has reported these already
    except ValueError as err:
        raise UserError(f"{path}: [roles]: {err}") from None


def console(
    port: Annotated[int, typer.Option(help="TCP port to serve on (0 picks a free one).")] = 8080,
    bind: Annotated[
        str,
        typer.Option(
            help="Address to listen on. The default serves this machine only; 0.0.0.0 serves "
            "every network (the console has no login: only on a trusted network)."
        ),
    ] = "127.0.0.1",
    background: Annotated[
        Path | None,
        typer.Option(
            help="An image (PNG, JPEG, WebP, SVG) stretched over the workspace rectangle."
        ),
    ] = None,
    outline: Annotated[
        Path | None,
        typer.Option(help="A GeoJSON file (WGS84) of outlines to draw, e.g. the field's boundary."),
    ] = None,
    config: ConfigOpt = None,
    swarm: SwarmOpt = None,
    connect: ConnectOpt = None,
    operator: OperatorOpt = None,
) -> None:
    """Serve a live operator console for the swarm on http://BIND:PORT/ until Ctrl-C."""
    from tools.console.server import IMAGE_TYPES, ConsoleApp, outline_from_geojson, serve
    from tools.console.state import SwarmView
    from tools.ops.client import client_settings

    if not 0 <= port <= 65535:
        raise UserError(f"--port must be in 0..65535, got {port}")
    settings = client_settings(config, swarm, connect, operator)
    roles = _roles(config)
    lines = outline_from_geojson(settings, outline) if outline is not None else None
    if background is not None:
        if background.suffix.lower() not in IMAGE_TYPES:
            raise UserError(
                f"--background must be one of {', '.join(sorted(IMAGE_TYPES))}, "
                f"got {background.name!r}"
            )
        if not background.is_file():
            raise UserError(f"cannot read {background}: no such file")
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.WARNING, format="swarmctl console: %(message)s")
    view = SwarmView(settings, roles)  # type: ignore[arg-type]
    app = ConsoleApp(
        settings,
        view,
        background,
        lines,
        metres_known=(config or os.environ.get("SWARMCTL_CONFIG")) is not None,
        bind=bind,
    )
    server = serve(app, port)

    def stop(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        view.start()
        deadline = time.monotonic() + 2.0
        while not view.live_agents() and time.monotonic() < deadline:
            time.sleep(0.1)
        if not view.live_agents():
            where = ", ".join(settings.zenoh.connect) or "multicast"
            typer.echo(
                f"warning: no agent of swarm {settings.swarm!r} visible yet via {where}; "
                "the page shows them as they appear",
                err=True,
            )
        typer.echo(
            f"console for swarm {settings.swarm} (operator {settings.operator}) at "
            f"{server.url}  Ctrl-C to stop"
        )
        from tools.console.server import is_loopback

        if not is_loopback(bind):
            typer.echo(
                f"warning: serving on {bind}: anyone who reaches this port can command the swarm",
                err=True,
            )
        server.serve_forever(poll_interval=0.25)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        server.server_close()
        view.close()


def register(app: typer.Typer) -> None:
    """Mount `console` on `swarmctl`."""
    app.command("console")(console)


def main(argv: list[str] | None = None) -> None:
    """`python -m tools.console`: the same command without the rest of `swarmctl`."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command()(console)
    try:
        app(args=argv, prog_name="swarmctl console")
    except UserError as err:
        print(f"swarmctl: {err}", file=sys.stderr)
        raise SystemExit(2) from None
