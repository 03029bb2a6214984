"""Real daemons on loopback for `swarmctl bench hostile` (and its tests), and what they say.

A `HostileFleet` is `count` `swarmd` processes of one unsigned swarm on plain TCP loopback
(`tools.sim.fleet`), each dialling the others. `Watch` follows their states from an observer
session (`tools.ops.observe`): how often each publishes, how its loop ticks, what it counts
as rejected. `exit_times` sends SIGTERM to all at once and times each exit.
"""

from __future__ import annotations

import os
import re
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.models import AgentState
from swarmd.store import read_records
from tools.errors import UserError
from tools.ops.observe import SwarmObserver
from tools.sim.fleet import DaemonProcess, dump_toml, free_ports, mesh_zenoh

SWARM = "hostile"
RATE_HZ = 10.0
STATE_HZ = 10.0


@dataclass
class HostileFleet:
    root: Path
    count: int = 2
    sync_period_s: float = 2.0
    extra: dict[str, Any] = field(default_factory=dict)
    """More config tables, merged into every daemon's config."""
    daemons: dict[str, DaemonProcess] = field(default_factory=dict)
    ports: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        agents = [f"r{i:02d}" for i in range(self.count)]
        self.ports = dict(zip(agents, free_ports(self.count), strict=True))
        for agent in agents:
            self.write_config(agent)
            path = self.root / f"{agent}.toml"
            self.daemons[agent] = DaemonProcess(agent, path, self.root / f"{agent}.log")

    def write_config(self, agent: str) -> None:
        port = self.ports[agent]
        others = [p for a, p in self.ports.items() if a != agent]
        config: dict[str, Any] = {
            "swarm": SWARM,
            "agent": agent,
            "data_dir": str(self.data_dir(agent)),
            "loop": {
                "rate_hz": RATE_HZ,
                "ck_publish_hz": 2.0,
                "state_publish_hz": STATE_HZ,
                "peer_timeout_s": 3.0,
                "sync_period_s": self.sync_period_s,
            },
            "dynamics": {"model": "single_integrator", "max_speed_mps": 2.0},
            "workspace": {"width_m": 20.0, "height_m": 20.0},
            "zenoh": mesh_zenoh(port, others),
        }
        for key, value in self.extra.items():
            if isinstance(value, dict) and isinstance(config.get(key), dict):
                config[key] = {**config[key], **value}
            else:
                config[key] = value
        (self.root / f"{agent}.toml").write_text(dump_toml(config))

    def data_dir(self, agent: str) -> Path:
        return self.root / f"{agent}-data"

    @property
    def endpoints(self) -> list[str]:
        return [f"tcp/127.0.0.1:{p}" for p in self.ports.values()]

    def start(self) -> None:
        for daemon in self.daemons.values():
            daemon.start()

    def check_running(self) -> None:
        for daemon in self.daemons.values():
            if not daemon.running:
                code = daemon.process.returncode if daemon.process is not None else None
                raise UserError(
                    f"daemon {daemon.agent} exited (code {code}); its log ends:\n"
                    f"{daemon.log_text()[-1500:]}"
                )

    def alive(self) -> dict[str, bool]:
        return {a: d.running for a, d in self.daemons.items()}

    def exit_times(self, timeout: float = 30.0) -> dict[str, float | None]:
        """SIGTERM every daemon at once; seconds until each exited (None: it did not within
        `timeout`, and was then killed)."""
        start = time.monotonic()
        for daemon in self.daemons.values():
            if daemon.process is not None and daemon.process.poll() is None:
                daemon.process.send_signal(signal.SIGTERM)
        out: dict[str, float | None] = {}
        pending = {a: d for a, d in self.daemons.items() if d.process is not None}
        while pending and time.monotonic() - start < timeout:
            for agent, daemon in list(pending.items()):
                assert daemon.process is not None
                if daemon.process.poll() is not None:
                    out[agent] = time.monotonic() - start
                    del pending[agent]
            time.sleep(0.005)
        for agent in pending:
            out[agent] = None
        self.stop()
        return out

    def stop(self) -> None:
        for daemon in self.daemons.values():
            if daemon.process is not None and daemon.process.poll() is None:
                daemon.process.send_signal(signal.SIGTERM)
        for daemon in self.daemons.values():
            daemon.terminate()

    def stored_events(self, agent: str) -> set[str]:
        """Ids of the events in `agent`'s store on disk (read after it stopped)."""
        records = read_records(self.data_dir(agent))
        return {key for kind, key in records if kind == "event"}

    def log_counts(self, agent: str) -> dict[str, int]:
        """What the daemon's last shutdown line counted: rejected and evicted messages."""
        text = self.daemons[agent].log_text()
        found = re.findall(
            r"stopped after \d+ ticks \((\d+) overruns, (\d+) rejected, (\d+) ev", text
        )
        if not found:
            return {}
        overruns, rejected, evicted = (int(v) for v in found[-1])
        return {"overruns": overruns, "rejected": rejected, "evicted": evicted}


@dataclass
class Window:
    """What the daemons' states showed over one stretch of time, per agent."""

    seconds: float = 0.0
    states: dict[str, int] = field(default_factory=dict)
    max_gap_s: dict[str, float] = field(default_factory=dict)
    ticks: dict[str, int] = field(default_factory=dict)
    overruns: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def state_hz(self) -> dict[str, float]:
        return {a: n / self.seconds for a, n in self.states.items()} if self.seconds else {}

    def tick_hz(self) -> dict[str, float]:
        return {a: n / self.seconds for a, n in self.ticks.items()} if self.seconds else {}


class Watch:
    """Follows every daemon's state; `window` measures a stretch of time while `during`
    runs (or sleeps)."""

    def __init__(self, fleet: HostileFleet) -> None:
        self.fleet = fleet
        self.observer = SwarmObserver(SWARM, fleet.endpoints, ck=False)

    @property
    def states(self) -> dict[str, AgentState]:
        self.observer.drain()
        return self.observer.states

    def wait(
        self, condition: Callable[[dict[str, AgentState]], bool], timeout: float, what: str
    ) -> float:
        """Seconds until `condition(states)` held; UserError naming `what` past `timeout`."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            if condition(self.states):
                return time.monotonic() - start
            self.fleet.check_running()
            time.sleep(0.05)
        detail = {a: (len(s.peers), s.events_known) for a, s in sorted(self.states.items())}
        raise UserError(
            f"timed out after {timeout:.0f} s waiting for {what} (peers, events): {detail}"
        )

    def wait_meshed(self, timeout: float = 90.0) -> float:
        """Seconds until every daemon of the fleet counts all the others (see `wait`)."""
        count = self.fleet.count
        return self.wait(
            lambda s: len(s) == count and all(len(x.peers) >= count - 1 for x in s.values()),
            timeout,
            "the daemons to count each other",
        )

    def window(self, during: Callable[[], None] | float) -> Window:
        """Run `during` (or sleep that many seconds) and measure the states meanwhile."""
        self.observer.drain()
        before = dict(self.observer.states)
        start = time.monotonic()
        result = Window()
        last: dict[str, float] = {}
        gaps: dict[str, float] = {}
        counts: dict[str, int] = {}

        def take() -> None:
            for item in self.observer.drain():
                if item.kind != "state":
                    continue
                at = item.wall_ns / 1e9
                if item.agent in last:
                    gaps[item.agent] = max(gaps.get(item.agent, 0.0), at - last[item.agent])
                last[item.agent] = at
                counts[item.agent] = counts.get(item.agent, 0) + 1

        first_wall = time.time()
        if callable(during):
            during_done = _in_thread(during)
            while not during_done():
                take()
                time.sleep(0.02)
        else:
            end = start + during
            while time.monotonic() < end:
                take()
                time.sleep(0.02)
        take()
        result.seconds = time.monotonic() - start
        end_wall = time.time()
        for agent in self.fleet.daemons:
            # A gap still open at the end counts too (a daemon that stopped publishing).
            tail = end_wall - last.get(agent, first_wall)
            result.max_gap_s[agent] = max(gaps.get(agent, 0.0), tail)
            result.states[agent] = counts.get(agent, 0)
            now_state, then = self.observer.states.get(agent), before.get(agent)
            if now_state is not None and then is not None:
                result.ticks[agent] = now_state.loop.ticks - then.loop.ticks
                result.overruns[agent] = now_state.loop.overruns - then.loop.overruns
                result.rejected[agent] = now_state.loop.rejected - then.loop.rejected
        return result

    def close(self) -> None:
        self.observer.close()


def _in_thread(work: Callable[[], None]) -> Callable[[], bool]:
    """Start `work` on a thread; the returned function tells whether it finished (and
    re-raises its error once it did)."""
    import threading

    errors: list[BaseException] = []

    def run() -> None:
        try:
            work()
        except BaseException as err:  # handed to the caller's thread
            errors.append(err)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()

    def done() -> bool:
        if thread.is_alive():
            return False
        if errors:
            raise errors[0]
        return True

    return done


def hears_everyone(session: Any, fleet: HostileFleet, timeout: float = 60.0) -> None:
    """Wait until `session` hears a state from every daemon: its links are up and the
    daemons' subscriptions known, so what it puts next reaches them (a put from a session
    that is still connecting goes nowhere)."""
    import zenoh

    from protocol import keys

    heard: set[str] = set()
    subscriber = session.declare_subscriber(keys.all_state(SWARM), zenoh.handlers.RingChannel(256))
    try:
        start = time.monotonic()
        while heard != set(fleet.daemons):
            if time.monotonic() - start > timeout:
                raise UserError(f"a session heard only {sorted(heard)} within {timeout:.0f} s")
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.05)
                continue
            heard.add(str(sample.key_expr).split("/")[3])
    finally:
        subscriber.undeclare()
    time.sleep(0.5)  # and our own declarations have reached them


def machine_load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"
