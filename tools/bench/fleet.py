"""A fleet of real `swarmd` processes on loopback for the benches (`bench bus`, `bench hostile`).

`LoopbackFleet` writes `count` configs of one swarm on plain TCP loopback (`tools.sim.fleet`:
each daemon listens on a port of its own and dials the others), starts the daemons, tells
when they count each other (`meshed`), stops them (SIGTERM to all at once, so they shut down
in parallel) and reads what they left: their stores on disk and their last log line. The
benches differ only in the config tables they pass (`tables`, `extra`) and in how they dial
(`one_sided`).
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from protocol.models import AgentState
from swarmd.store import read_records
from tools.errors import UserError
from tools.sim.fleet import DaemonProcess, dump_toml, free_ports, mesh_zenoh


def merge_tables(config: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """`config` with `extra` merged in: a table into a table key by key, anything else
    replacing what was there."""
    merged = dict(config)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


class LoopbackFleet:
    """`count` daemons `r00`, `r01`, ... of swarm `swarm`, configured but not started.

    `tables`: config tables every daemon gets (`loop`, `dynamics`, ...), between its identity
    and its `[zenoh]` table; `extra`: merged over the whole config last (`merge_tables`);
    `one_sided`: dial only higher ports without gossip (`tools.sim.fleet.mesh_zenoh`).
    """

    def __init__(
        self,
        root: Path,
        count: int,
        swarm: str,
        tables: Mapping[str, Any],
        *,
        extra: Mapping[str, Any] | None = None,
        one_sided: bool = False,
    ) -> None:
        if count < 1:
            raise ValueError(f"a fleet needs at least 1 daemon, got count={count}")
        self.root = root
        self.count = count
        self.swarm = swarm
        self.daemons: dict[str, DaemonProcess] = {}
        self.root.mkdir(parents=True, exist_ok=True)
        agents = [f"r{i:02d}" for i in range(count)]
        self.ports: dict[str, int] = dict(zip(agents, free_ports(count), strict=True))
        for agent, port in self.ports.items():
            others = [p for a, p in self.ports.items() if a != agent]
            config: dict[str, Any] = {
                "swarm": swarm,
                "agent": agent,
                "data_dir": str(self.data_dir(agent)),
                **tables,
                "zenoh": mesh_zenoh(port, others, one_sided=one_sided),
            }
            path = self.root / f"{agent}.toml"
            path.write_text(dump_toml(merge_tables(config, extra or {})))
            self.daemons[agent] = DaemonProcess(agent, path, self.root / f"{agent}.log")

    def data_dir(self, agent: str) -> Path:
        return self.root / f"{agent}-data"

    @property
    def endpoints(self) -> list[str]:
        return [f"tcp/127.0.0.1:{p}" for p in self.ports.values()]

    def pids(self) -> dict[str, int]:
        return {a: d.process.pid for a, d in self.daemons.items() if d.process is not None}

    def start(self) -> None:
        for daemon in self.daemons.values():
            daemon.start()

    def alive(self) -> dict[str, bool]:
        return {a: d.running for a, d in self.daemons.items()}

    def check_running(self) -> None:
        """UserError with the end of its log if a daemon has exited."""
        for daemon in self.daemons.values():
            if not daemon.running:
                code = daemon.process.returncode if daemon.process is not None else None
                tail = daemon.log_text()[-1500:]
                raise UserError(
                    f"daemon {daemon.agent} exited (code {code}); its log ends:\n{tail}"
                )

    def meshed(self, states: Mapping[str, AgentState]) -> bool:
        """Whether these states (the newest of each agent) show every daemon counting all
        the others."""
        want = self.count - 1
        return len(states) == self.count and all(len(s.peers) >= want for s in states.values())

    def stop(self) -> None:
        """SIGTERM to all first so they shut down in parallel, then collect each (SIGKILL
        after 5 s)."""
        for daemon in self.daemons.values():
            if daemon.process is not None and daemon.process.poll() is None:
                daemon.process.send_signal(signal.SIGTERM)
        for daemon in self.daemons.values():
            daemon.terminate()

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

    def stored_events(self, agent: str) -> set[str]:
        """Ids of the events in `agent`'s store on disk (read after it stopped)."""
        records = read_records(self.data_dir(agent))
        return {key for kind, key in records if kind == "event"}

    def log_counts(self, agent: str) -> dict[str, int]:
        """What the daemon's last shutdown line counted: overruns, rejected and evicted
        messages ({} before it logged one)."""
        text = self.daemons[agent].log_text()
        found = re.findall(
            r"stopped after \d+ ticks \((\d+) overruns, (\d+) rejected, (\d+) ev", text
        )
        if not found:
            return {}
        overruns, rejected, evicted = (int(v) for v in found[-1])
        return {"overruns": overruns, "rejected": rejected, "evicted": evicted}


__all__ = ["LoopbackFleet", "merge_tables"]
