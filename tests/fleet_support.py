"""Shared test support: a fleet of real daemons on loopback, an observer session, and
`swarmctl` run in-process against them."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import zenoh

from protocol import codec, keys
from protocol.models import AgentState
from swarmd.bus import close_session
from tools.bench.fleet import merge_tables
from tools.cli import main as swarmctl
from tools.sim.fleet import DaemonProcess, dump_toml, free_ports, mesh_zenoh

if TYPE_CHECKING:
    from tools.mavsim import RoverSimulator


def base_config(
    swarm: str, agent: str, data_dir: Path, port: int, peers: list[int], **overrides: Any
) -> dict[str, Any]:
    config: dict[str, Any] = {
        "swarm": swarm,
        "agent": agent,
        "data_dir": str(data_dir),
        "loop": {"rate_hz": 10.0, "ck_publish_hz": 2.0, "peer_timeout_s": 3.0},
        "dynamics": {"model": "single_integrator", "max_speed_mps": 2.0},
        "workspace": {"width_m": 20.0, "height_m": 20.0},
        "zenoh": mesh_zenoh(port, peers),
    }
    return merge_tables(config, overrides)


class Fleet:
    """N daemons in one swarm, each listening on its own loopback port, dialling all others."""

    def __init__(
        self,
        root: Path,
        swarm: str,
        agents: list[str],
        overrides: dict[str, dict[str, Any]] | None = None,
    ) -> None:
        self.root = root
        self.swarm = swarm
        self.ports = dict(zip(agents, free_ports(len(agents)), strict=True))
        self.daemons: dict[str, DaemonProcess] = {}
        for agent in agents:
            self.add(agent, **(overrides or {}).get(agent, {}))

    def add(self, agent: str, port: int | None = None, **overrides: Any) -> DaemonProcess:
        if port is None:
            port = self.ports.get(agent) or free_ports(1)[0]
        self.ports[agent] = port
        others = [p for a, p in self.ports.items() if a != agent]
        config = base_config(
            self.swarm, agent, self.root / f"{agent}-data", port, others, **overrides
        )
        path = self.root / f"{agent}.toml"
        path.write_text(dump_toml(config))
        daemon = DaemonProcess(agent, path, self.root / f"{agent}.log")
        self.daemons[agent] = daemon
        return daemon

    @property
    def endpoints(self) -> list[str]:
        return [f"tcp/127.0.0.1:{p}" for p in self.ports.values()]

    def start(self, *agents: str) -> None:
        for agent in agents or tuple(self.daemons):
            self.daemons[agent].start()

    def stop_all(self, timeout: float = 5.0) -> dict[str, int | None]:
        """SIGTERM each daemon and wait up to `timeout` for it (then SIGKILL); exit codes."""
        return {a: d.terminate(timeout) for a, d in self.daemons.items()}

    def logs(self) -> str:
        return "\n".join(f"--- {a}\n{d.log_text()[-3000:]}" for a, d in self.daemons.items())


class Observer:
    """A Zenoh session in the test process that hears every agent's state."""

    def __init__(self, swarm: str, endpoints: list[str]) -> None:
        config = {
            "mode": "peer",
            "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
            "connect": {"endpoints": endpoints},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tx": {"lease": 1000, "keep_alive": 4}}},
        }
        self.swarm = swarm
        self.session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
        self.subscriber = self.session.declare_subscriber(
            keys.all_state(swarm), zenoh.handlers.RingChannel(8192)
        )
        self.states: dict[str, AgentState] = {}
        self.received: dict[str, float] = {}
        self.bad_states = 0

    def pump(self) -> None:
        while True:
            sample = self.subscriber.try_recv()
            if sample is None:
                return
            try:
                state = codec.decode(sample.payload.to_bytes(), AgentState)
            except codec.DecodeError:
                self.bad_states += 1  # the hostile-input tests put garbage on state keys too
                continue
            self.states[state.agent] = state
            self.received[state.agent] = time.monotonic()

    def fresh(self, max_age: float = 1.0) -> dict[str, AgentState]:
        self.pump()
        now = time.monotonic()
        return {a: s for a, s in self.states.items() if now - self.received[a] <= max_age}

    def wait_for(
        self,
        condition: Callable[[dict[str, AgentState]], bool],
        timeout: float,
        what: str,
        fleet: Fleet | None = None,
        max_age: float = 1.0,
    ) -> float:
        """Wait until `condition(states heard within max_age s)` holds; return the seconds
        it took. A larger `max_age` for conditions on what a state says rather than on its
        being current (a starved daemon publishes late)."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            if condition(self.fresh(max_age)):
                return time.monotonic() - start
            time.sleep(0.05)
        detail = {
            a: (len(s.peers), s.events_known, s.phi_revision)
            for a, s in self.fresh(max_age).items()
        }
        logs = fleet.logs() if fleet is not None else ""
        raise AssertionError(
            f"timed out after {timeout} s waiting for {what}; "
            f"(peers, events, phi_rev) = {detail}\n{logs}"
        )

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        self.subscriber.undeclare()
        close_session(self.session)


def meshed(count: int) -> Callable[[dict[str, AgentState]], bool]:
    """A condition for `Observer.wait_for`: `count` daemons, each counting all the others."""
    return lambda s: len(s) == count and all(len(x.peers) == count - 1 for x in s.values())


START_TIMEOUT_S = 120.0
"""The least `observed` waits for a fleet to start (a deadline, not an expectation)."""


@contextmanager
def observed(
    fleet: Fleet,
    until: Callable[[dict[str, AgentState]], bool] | None = None,
    timeout: float = 30.0,
    what: str | None = None,
) -> Iterator[Observer]:
    """Start every daemon of `fleet`, join it as an observer and wait until `until` holds
    (by default: every daemon counts all the others); close the observer and stop the fleet
    on the way out.

    `timeout` is at least `START_TIMEOUT_S`: on a loaded 2-core machine (load 20 and more)
    four daemons took over 30 s to import, open Zenoh and publish a first state."""
    fleet.start()
    observer = Observer(fleet.swarm, fleet.endpoints)
    count = len(fleet.daemons)
    timeout = max(timeout, START_TIMEOUT_S)
    try:
        observer.wait_for(
            until or meshed(count), timeout, what or f"{count} daemons counting each other", fleet
        )
        yield observer
    finally:
        observer.close()
        fleet.stop_all()


RoverAndDaemon = tuple["RoverSimulator", Fleet, Observer]
"""What `tests/swarmd/conftest.py`'s `rover_daemon` factory starts."""


def mavlink_rover(
    origin: tuple[float, float],
    connection: str,
    max_speed_mps: float = 2.0,
    max_turn_rate: float = 1.5,
    **mavlink: Any,
) -> dict[str, Any]:
    """`Fleet.add` overrides for a unicycle rover on an autopilot at `connection`, in a
    30 m x 30 m workspace whose origin is `origin` (lat, lon); `mavlink` adds to its
    `[vehicle.mavlink]` section."""
    return {
        "workspace": {
            "width_m": 30.0,
            "height_m": 30.0,
            "origin_lat": origin[0],
            "origin_lon": origin[1],
        },
        "dynamics": {
            "model": "unicycle",
            "max_speed_mps": max_speed_mps,
            "max_turn_rate": max_turn_rate,
        },
        "vehicle": {
            "backend": "mavlink",
            "mavlink": {"connection": connection, "allow_arm": True, **mavlink},
        },
    }


def run_swarmctl(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run `swarmctl args` in-process: (exit code, stdout, stderr)."""
    code = 0
    try:
        swarmctl(args)
    except SystemExit as exit_:
        code = int(exit_.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def connect_args(fleet: Fleet) -> list[str]:
    """`swarmctl` options that reach `fleet`: its swarm and every daemon's endpoint."""
    out = ["--swarm", fleet.swarm]
    for endpoint in fleet.endpoints:
        out += ["--connect", endpoint]
    return out
