"""`swarmctl bench bus`: the fleet of real daemons it measures (a `LoopbackFleet`), and the
statistics it keeps."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmd import defaults
from swarmd.zenoh_runtime import DEFAULT_RX_THREADS
from tools.bench.fleet import LoopbackFleet
from tools.errors import UserError
from tools.ops.observe import Received, SwarmObserver

SWARM = "bench"
READY_TIMEOUT_S = 90.0
EVENT_TIMEOUT_S = 5.0
POLL_S = 0.001
SETTLE_S = 2.0
CK_PUBLISH_HZ = defaults.CK_PUBLISH_HZ  # the deployed rate

TARGET_EVENT_P99_MS = 50.0
TARGET_OVERRUN_PCT = 1.0
TARGET_RSS_MB = 100.0
TARGET_CK_BYTES_PER_S = 1000.0


# -- the fleet ------------------------------------------------------------------------------


class BenchFleet(LoopbackFleet):
    """`count` daemons of swarm `bench` on loopback, each pair linked once (`one_sided`: a
    fleet of 16 started at once, all dialling all with gossip, left 1 or 2 without links).

    A fleet larger than `zenoh_runtime.DEFAULT_RX_THREADS` gets one Zenoh receive worker per
    daemon, as `[zenoh] rx_threads` tells a swarm that size to deploy (a split must not
    stall its links), so N = 32 measures what 32 robots would run."""

    def __init__(
        self,
        root: Path,
        count: int,
        rate_hz: float,
        state_publish_hz: float,
        ck_publish_hz: float = CK_PUBLISH_HZ,
    ) -> None:
        loop = {
            "rate_hz": rate_hz,
            "ck_publish_hz": ck_publish_hz,
            "state_publish_hz": state_publish_hz,
        }
        extra = {}
        if count > DEFAULT_RX_THREADS:
            extra = {"zenoh": {"rx_threads": count}}
        super().__init__(root, count, SWARM, {"loop": loop}, extra=extra, one_sided=True)


def wait_ready(
    fleet: LoopbackFleet,
    observer: SwarmObserver,
    timeout: float = READY_TIMEOUT_S,
    sink: Callable[[list[Received]], None] | None = None,
) -> float:
    """Until every daemon publishes a state that counts all the others; returns seconds."""
    start = time.monotonic()
    while True:
        items = observer.drain()
        if sink is not None:
            sink(items)
        states = observer.states
        if fleet.meshed(states):
            return time.monotonic() - start
        if time.monotonic() - start > timeout:
            counts = {a: len(s.peers) for a, s in sorted(states.items())}
            raise UserError(
                f"{fleet.count} daemons did not all count each other within "
                f"{timeout:.0f} s (peers counted: {counts})"
            )
        fleet.check_running()
        time.sleep(0.05)


# -- statistics -----------------------------------------------------------------------------


def summary(values: Sequence[float]) -> dict[str, float | int | None]:
    """count, p50, p99, max and mean (ms or whatever unit the values carry)."""
    if not values:
        return {"count": 0, "p50": None, "p99": None, "max": None, "mean": None}
    arr = np.asarray(values, dtype=np.float64)
    return {
        "count": len(values),
        "p50": round(float(np.percentile(arr, 50)), 3),
        "p99": round(float(np.percentile(arr, 99)), 3),
        "max": round(float(arr.max()), 3),
        "mean": round(float(arr.mean()), 3),
    }


@dataclass
class CkLatency:
    """c_k one-way latency: arrival wall time here minus the sender's CkUpdate.time."""

    observer: SwarmObserver
    samples_ms: list[float] = field(default_factory=list)

    def __call__(self, items: list[Received]) -> None:
        for item in items:
            if item.kind != "ck":
                continue
            ck = self.observer.decode_ck(item)
            if ck is not None:
                self.samples_ms.append(item.wall_ns / 1e6 - ck.time * 1e3)


@dataclass
class Traffic:
    """Payload bytes and samples per agent and kind, as they arrive here."""

    bytes: dict[tuple[str, str], int] = field(default_factory=dict)
    samples: dict[tuple[str, str], int] = field(default_factory=dict)

    def __call__(self, items: list[Received]) -> None:
        for item in items:
            key = (item.agent, item.kind)
            self.bytes[key] = self.bytes.get(key, 0) + len(item.payload)
            self.samples[key] = self.samples.get(key, 0) + 1
