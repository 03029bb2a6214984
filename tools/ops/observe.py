"""Watching a swarm from outside: a timestamping Zenoh observer and /proc readings.

`SwarmObserver` is a peer session that dials every daemon and stamps each state and c_k
sample with the local wall clock the moment Zenoh hands it over (a plain callback: Zenoh's
own callback thread, no decoding there), so latencies can be computed against the senders'
wall-clock stamps on one machine. The `/proc` helpers read a process's CPU time and memory,
and `tcp_bytes_sent` the kernel's per-socket byte counters (via `ss`), for benchmarks of a
fleet started with `tools.sim.fleet`.
"""

from __future__ import annotations

import collections
import os
import re
import shutil
import subprocess
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import zenoh

from protocol import codec, keys
from protocol.models import AgentState, CkUpdate
from swarmd.bus import close_session
from tools.zenoh_session import open_zenoh

SampleKind = Literal["state", "ck"]
INBOX_LIMIT = 500_000


def observer_zenoh_config(endpoints: Sequence[str], lease_ms: int = 1000) -> dict[str, Any]:
    """A peer that listens on an ephemeral loopback port and dials every given endpoint.

    The lease must equal the daemons' (asymmetric leases were measured to break recovery).
    """
    return {
        "mode": "peer",
        "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
        "connect": {"endpoints": list(endpoints)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}},
    }


@dataclass(frozen=True)
class Received:
    """One sample as it arrived: the key's agent, local wall time (ns) and raw payload."""

    kind: SampleKind
    agent: str
    wall_ns: int
    payload: bytes


class SwarmObserver:
    """A Zenoh session that hears every agent's state (and, optionally, c_k) with arrival times.

    Use as a context manager, or call `close()` in a `finally`: a process exits cleanly only
    once its callback subscribers and session are closed.
    """

    def __init__(
        self,
        swarm: str,
        endpoints: Sequence[str],
        *,
        ck: bool = True,
        lease_ms: int = 1000,
        watch: bool = True,
    ) -> None:
        """`watch`: every state at the full rate, as an operator sees it (the daemons put
        their full-rate states only while someone subscribes); False hears the peers' 1 Hz
        sync states only, so that the fleet runs as it does with nobody watching."""
        self.swarm = swarm
        self._inbox: collections.deque[Received] = collections.deque(maxlen=INBOX_LIMIT)
        config = observer_zenoh_config(endpoints, lease_ms)
        self.session = open_zenoh(config)
        self._subscribers = [
            self.session.declare_subscriber(
                keys.all_state(swarm) if watch else keys.all_sync(swarm), self._callback("state")
            )
        ]
        if ck:
            self._subscribers.append(
                self.session.declare_subscriber(keys.all_ck(swarm), self._callback("ck"))
            )
        self.states: dict[str, AgentState] = {}
        self.bad_samples = 0

    def _callback(self, kind: SampleKind) -> Any:
        inbox = self._inbox

        def on_sample(sample: zenoh.Sample) -> None:
            # Runs on a Zenoh thread: stamp first, then only copy bytes into the deque.
            now = time.time_ns()
            key = str(sample.key_expr)
            parts = key.split("/")
            agent = parts[3] if len(parts) == 5 else key
            inbox.append(Received(kind, agent, now, sample.payload.to_bytes()))

        return on_sample

    def drain(self) -> list[Received]:
        """Everything that arrived since the last call, oldest first; states are decoded
        into `states` (the newest per agent) on the way."""
        out: list[Received] = []
        while self._inbox:
            item = self._inbox.popleft()
            out.append(item)
            if item.kind == "state":
                state = self.decode_state(item)
                if state is not None:
                    self.states[state.agent] = state
        return out

    def decode_state(self, item: Received) -> AgentState | None:
        try:
            return codec.decode(item.payload, AgentState)
        except codec.DecodeError:
            self.bad_samples += 1
            return None

    def decode_ck(self, item: Received) -> CkUpdate | None:
        try:
            return codec.decode(item.payload, CkUpdate)
        except codec.DecodeError:
            self.bad_samples += 1
            return None

    def put(self, key: str, payload: bytes) -> None:
        """Publish like `swarmctl` does: reliable, blocking rather than dropping."""
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers = []
        close_session(self.session)

    def __enter__(self) -> SwarmObserver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- /proc ----------------------------------------------------------------------------------

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of `pid` so far (utime + stime from /proc/<pid>/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        text = f.read()
    # The command name (field 2) may hold spaces and parentheses: split after the last ')'.
    fields = text[text.rindex(")") + 2 :].split()
    utime, stime = int(fields[11]), int(fields[12])
    return (utime + stime) / CLOCK_TICKS


def host_cpu_seconds() -> float:
    """CPU time all cores have spent busy since boot (/proc/stat: all but idle and iowait)."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    # guest time is already counted in user and nice
    return (sum(fields[:8]) - idle) / CLOCK_TICKS


class CpuMeter:
    """CPU used by some processes, by this one and by the whole host over a window, in % of
    one core: what the others (tests, builds) took of a shared machine shows as `other`."""

    def __init__(self, pids: Iterable[int]) -> None:
        self.pids = list(pids)
        self.loadavg_start = os.getloadavg()[0]
        self.start = time.monotonic()
        self.host0 = host_cpu_seconds()
        self.own0 = cpu_seconds(os.getpid())
        self.procs0 = {p: cpu_seconds(p) for p in self.pids}

    def read(self) -> dict[str, Any]:
        """{"seconds", "per_pid": {pid: %}, "fleet", "bench", "host", "other" (all % of one
        core), "loadavg_1m_start", "loadavg_1m_end"}; the processes must still run."""
        elapsed = time.monotonic() - self.start
        per_pid = {p: 100.0 * (cpu_seconds(p) - c) / elapsed for p, c in self.procs0.items()}
        own = 100.0 * (cpu_seconds(os.getpid()) - self.own0) / elapsed
        host = 100.0 * (host_cpu_seconds() - self.host0) / elapsed
        fleet = sum(per_pid.values())
        return {
            "seconds": elapsed,
            "per_pid": per_pid,
            "fleet": fleet,
            "bench": own,
            "host": host,
            "other": max(0.0, host - fleet - own),
            "loadavg_1m_start": self.loadavg_start,
            "loadavg_1m_end": os.getloadavg()[0],
        }


def memory_bytes(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM (peak RSS) of `pid`, in bytes, from /proc/<pid>/status."""
    out: dict[str, int] = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            name, _, value = line.partition(":")
            if name in ("VmRSS", "VmHWM"):
                out[name] = int(value.split()[0]) * 1024
    return out


_SS_PID = re.compile(r"pid=(\d+),")
_SS_SENT = re.compile(r"\bbytes_sent:(\d+)")


def tcp_bytes_sent(pids: Iterable[int]) -> dict[int, int] | None:
    """Bytes each process has sent so far over its open TCP sockets (the kernel's tcp_info
    `bytes_sent`, retransmissions included), or None when `ss` is not available.

    A socket closed in between drops out of the sum: take deltas over a steady window.
    """
    wanted = set(pids)
    if shutil.which("ss") is None:
        return None
    try:
        text = subprocess.run(
            ["ss", "-tinpH", "state", "established"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    totals = dict.fromkeys(wanted, 0)
    owner: int | None = None
    for line in text.splitlines():
        # A socket is a line with the addresses and users:(...), then an indented info line.
        if not line[:1].isspace():
            match = _SS_PID.search(line)
            owner = int(match.group(1)) if match else None
            if owner not in wanted:
                owner = None
            sent = _SS_SENT.search(line)
        else:
            sent = _SS_SENT.search(line)
        if owner is not None and sent is not None:
            totals[owner] += int(sent.group(1))
    return totals
