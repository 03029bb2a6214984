"""The typer options `swarmctl` commands share: one definition each, the same flag and help
wherever a command takes it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

# -- reaching a swarm (every command that talks to one) ----------------------------------------
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="A robot or operator TOML.")]
SwarmOpt = Annotated[str | None, typer.Option("--swarm", help="The swarm id.")]
ConnectOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--connect", help="A Zenoh endpoint of a swarm member, e.g. tcp/127.0.0.1:7700 (repeat)."
    ),
]
OperatorOpt = Annotated[str | None, typer.Option("--operator", help="Your operator name.")]

# -- where and what an event is (`event ee`, `event dd`) ---------------------------------------
AtOpt = Annotated[str | None, typer.Option(help="X,Y in workspace units.")]
LatOpt = Annotated[float | None, typer.Option(help="Latitude, degrees.")]
LonOpt = Annotated[float | None, typer.Option(help="Longitude, degrees.")]
SigmaOpt = Annotated[float, typer.Option(help="Variance of the Gaussian, units^2.")]
EventIdOpt = Annotated[str | None, typer.Option("--id", help="The event id.")]
WeightOpt = Annotated[
    float, typer.Option(help="Relative weight among events of its kind (EEs, or DDs).")
]

# -- the vertices of a zone (`zone add`) -------------------------------------------------------
ZonePolygonOpt = Annotated[
    list[str] | None,
    typer.Option(help="Vertices 'X,Y X,Y X,Y ...' in workspace units (longer side = 1)."),
]
ZoneLonLatOpt = Annotated[
    list[str] | None, typer.Option(help="Vertices 'LON,LAT ...' in WGS84 degrees.")
]

# -- confirmed delivery (every command that sends an event, a command or a zone) --------------
WaitSOpt = Annotated[
    float,
    typer.Option(
        "--wait-s",
        min=0.1,
        # An operator who waits longer than ten minutes for a confirmation wants --no-wait
        # and `swarmctl events`; a typo of 1e9 would otherwise hang the CLI for decades.
        max=600.0,
        help="Seconds to wait until a daemon confirms it holds what was sent (sent again "
        "every second, at most 600); exit code 3 if none does.",
    ),
]
NoWaitOpt = Annotated[
    bool, typer.Option("--no-wait", help="Send once and do not wait for a confirmation.")
]
DEFAULT_WAIT_S = 5.0
