"""Fixtures for the core's tests and for a daemon on the MAVLink rover simulator."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from core_inputs import settings
from fleet_support import Fleet, Observer, RoverAndDaemon, mavlink_rover

from swarmd.core import AgentCore
from tools.mavsim import RoverSimulator, SimConfig
from tools.sim.fleet import free_ports


@pytest.fixture
def core() -> AgentCore:
    """A fresh explorer core in a 20 m x 20 m field."""
    return AgentCore(settings())


@pytest.fixture
def rover_daemon(tmp_path: Path) -> Iterator[Callable[..., RoverAndDaemon]]:
    """A factory: `rover_daemon(swarm, origin, start_m, ...)` starts the rover simulator on a
    UDP loopback port, one daemon `rover1` driving it (`mavlink_rover` overrides, then any
    `Fleet.add` overrides given) and an observer; all three stop after the test."""
    running: list[RoverAndDaemon] = []

    def start(
        swarm: str,
        origin: tuple[float, float],
        start_m: tuple[float, float],
        mavlink: dict[str, Any] | None = None,
        **overrides: Any,
    ) -> RoverAndDaemon:
        port = free_ports(1)[0]
        sim = RoverSimulator(
            SimConfig(
                origin_lat=origin[0],
                origin_lon=origin[1],
                start_east_m=start_m[0],
                start_north_m=start_m[1],
            ),
            udp_listen=[("127.0.0.1", port)],
        )
        sim.start()
        fleet = Fleet(tmp_path, swarm, [], None)
        rover = mavlink_rover(origin, f"udpout:127.0.0.1:{port}", **(mavlink or {}))
        fleet.add("rover1", **rover, **overrides)
        fleet.start()
        observer = Observer(swarm, fleet.endpoints)
        running.append((sim, fleet, observer))
        return sim, fleet, observer

    try:
        yield start
    finally:
        for sim, fleet, observer in running:
            observer.close()
            fleet.stop_all()
            sim.stop()
