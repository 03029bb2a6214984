"""`mavsim run`: the simulator as its own process."""

from __future__ import annotations

import logging
import signal
import threading
import time
from typing import Annotated

import typer

from tools.mavsim.config import SimConfig, mode_number
from tools.mavsim.links import parse_hostport
from tools.mavsim.sim import RoverSimulator

app = typer.Typer(help="A MAVLink rover speaking ArduRover's GUIDED subset (see tools.mavsim).")


@app.callback()
def _main() -> None:
    """ArduRover-like MAVLink rover simulator."""


def _addrs(values: list[str] | None, option: str) -> list[tuple[str, int]]:
    out = []
    for v in values or []:
        try:
            out.append(parse_hostport(v))
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint=option) from None
    return out


@app.command()
def run(
    udp_out: Annotated[
        list[str] | None, typer.Option(help="Stream to HOST:PORT (driver: udpin:HOST:PORT).")
    ] = None,
    udp_listen: Annotated[
        list[str] | None, typer.Option(help="Listen on HOST:PORT (driver: udpout:HOST:PORT).")
    ] = None,
    tcp_listen: Annotated[
        list[str] | None, typer.Option(help="TCP server on HOST:PORT (driver: tcp:HOST:PORT).")
    ] = None,
    control: Annotated[
        str | None, typer.Option(help="UDP control port HOST:PORT (mode/arm/drop/state).")
    ] = None,
    origin_lat: Annotated[float, typer.Option(help="EKF origin latitude, deg.")] = -35.363261,
    origin_lon: Annotated[float, typer.Option(help="EKF origin longitude, deg.")] = 149.165230,
    origin_alt: Annotated[float, typer.Option(help="EKF origin altitude, m.")] = 584.0,
    start_east: Annotated[float, typer.Option(help="Start, metres east of the origin.")] = 0.0,
    start_north: Annotated[float, typer.Option(help="Start, metres north of the origin.")] = 0.0,
    start_heading: Annotated[float, typer.Option(help="Start compass heading, deg.")] = 0.0,
    sysid: Annotated[int, typer.Option(help="MAVLink system id.")] = 1,
    compid: Annotated[int, typer.Option(help="MAVLink component id.")] = 1,
    mode: Annotated[
        str, typer.Option(help="Mode at boot: MANUAL, HOLD, RTL or GUIDED.")
    ] = "MANUAL",
    armed: Annotated[bool, typer.Option(help="Boot armed.")] = False,
    wp_speed: Annotated[float, typer.Option(help="WP_SPEED, m/s.")] = 3.0,
    boot_scale: Annotated[
        float, typer.Option(help="Boot timeline factor (1 = SITL's: fix 10 s, origin 20 s).")
    ] = 0.1,
    fs_gcs: Annotated[bool, typer.Option(help="FS_GCS_ENABLE (HOLD on GCS loss).")] = False,
    gcs_sysid: Annotated[int, typer.Option(help="SYSID_MYGCS for the GCS failsafe.")] = 255,
    duration: Annotated[float, typer.Option(help="Exit after this many seconds; 0 = never.")] = 0.0,
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="Log mode changes, texts.")
    ] = False,
) -> None:
    """Run one simulated rover until interrupted."""
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING)
    try:
        config = SimConfig(
            origin_lat=origin_lat,
            origin_lon=origin_lon,
            origin_alt_m=origin_alt,
            start_east_m=start_east,
            start_north_m=start_north,
            start_heading_deg=start_heading,
            sysid=sysid,
            compid=compid,
            initial_mode=mode_number(mode),
            armed=armed,
            wp_speed=wp_speed,
            boot_scale=boot_scale,
            fs_gcs_enable=fs_gcs,
            gcs_sysid=gcs_sysid,
        )
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    outs = _addrs(udp_out, "--udp-out")
    listens = _addrs(udp_listen, "--udp-listen")
    tcps = _addrs(tcp_listen, "--tcp-listen")
    if not (outs or listens or tcps):
        outs = [("127.0.0.1", 14550)]
    sim = RoverSimulator(config, udp_listen=listens, udp_out=outs, tcp_listen=tcps)
    if control:
        host, port = _addrs([control], "--control")[0]
        sim.serve_control(host, port)
    done = threading.Event()

    def _quit(signum: int, _frame: object) -> None:
        done.set()

    signal.signal(signal.SIGINT, _quit)
    signal.signal(signal.SIGTERM, _quit)
    sim.start()
    where = ", ".join(f"{h}:{p}" for h, p in sim.addresses)
    typer.echo(f"mavsim sysid {sysid} on {where}" + (f", control {control}" if control else ""))
    deadline = time.monotonic() + duration if duration > 0 else None
    try:
        while not done.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                break
            done.wait(0.2)
    finally:
        sim.stop()
