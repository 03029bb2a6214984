"""A pure-Zenoh reproduction of what a split does to the links that stay up.

No daemon, no swarmd logic: each node is one Zenoh session opened with exactly the config a
daemon builds (`swarmd.bus.zenoh_config_dict`), publishing a heartbeat at a fixed rate on
its own key and subscribing to everyone's. The driver starts one node per namespace, splits
them into halves with packet filters, heals, and prints, for every pair that stayed on the
same side, the longest silence during the split. With Zenoh behaving, that silence is one
heartbeat period; anything longer is the transport, not us.

    swarmctl partition probe --repeat 5
    swarmctl partition probe --zenoh '{"transport": {"unicast": {"lowlatency": false}}}'

The node side runs as ``python -m tools.partition.zenoh_probe node ...`` inside a namespace.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PORT = 7447
KEY_PREFIX = "probe"
"""Heartbeats go on ``probe/<node>``."""


def node_config(
    listen: Sequence[str], connect: Sequence[str], extra: dict[str, Any] | None
) -> dict[str, Any]:
    """The Zenoh config of a daemon with these endpoints, plus ``extra`` merged in."""
    from swarmd.bus import merge_config, zenoh_config_dict
    from swarmd.config import ZenohConfig

    data = zenoh_config_dict(ZenohConfig(listen=tuple(listen), connect=tuple(connect)))
    if extra:
        merge_config(data, extra)
    return data


def run_node(args: argparse.Namespace) -> int:
    """Publish heartbeats and log every one heard, until SIGTERM or ``--seconds``."""
    import signal

    import zenoh

    extra = json.loads(args.zenoh) if args.zenoh else None
    config = zenoh.Config.from_json5(json.dumps(node_config(args.listen, args.connect, extra)))
    heard: list[tuple[float, str, int]] = []
    lock = threading.Lock()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    sources: set[str] = set()
    ready = Path(args.out + ".ready")

    def on_sample(sample: zenoh.Sample) -> None:
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        seq = int(sample.payload.to_bytes()[:12])
        with lock:
            heard.append((time.time(), source, seq))
            if len(sources) < args.expect:
                sources.add(source)
                if len(sources) == args.expect:
                    ready.touch()

    period = 1.0 / args.rate_hz
    # A daemon's state is about this size; the payload's length is not what is probed.
    padding = b" " * max(0, args.size - 12)
    with zenoh.open(config) as session:
        session.declare_subscriber(f"{KEY_PREFIX}/*", on_sample)
        publisher = session.declare_publisher(f"{KEY_PREFIX}/{args.name}")
        seq = 0
        deadline = time.monotonic() + args.seconds
        next_at = time.monotonic()
        while not stop.is_set() and time.monotonic() < deadline:
            publisher.put(b"%012d" % seq + padding)
            seq += 1
            next_at += period
            stop.wait(max(0.0, next_at - time.monotonic()))
    with lock:
        Path(args.out).write_text(json.dumps({"name": args.name, "heard": heard}))
    return 0


def longest_silences(
    heard: Sequence[tuple[float, str, int]], start: float, end: float
) -> dict[str, float]:
    """Per source, the longest gap between heartbeats within [start, end], seconds.

    A source never heard in the window counts the whole window.
    """
    times: dict[str, list[float]] = {}
    for at, source, _seq in heard:
        if start <= at <= end:
            times.setdefault(source, []).append(at)
    gaps: dict[str, float] = {}
    for source, ats in times.items():
        points = [start, *sorted(ats), end]
        gaps[source] = max(b - a for a, b in itertools.pairwise(points))
    return gaps


def node_environment(rx_threads: int) -> dict[str, str]:
    """The nodes' environment: Zenoh's own runtime for 0, else `rx_threads` receive workers."""
    from swarmd.zenoh_runtime import ENV, runtime_spec

    env = {k: v for k, v in os.environ.items() if k != ENV}
    if rx_threads:
        env[ENV] = runtime_spec(rx_threads)
    return env


def probe_once(
    agents: int,
    rx_threads: int = 0,
    split_at: float = 4.0,
    split_for: float = 12.0,
    after: float = 4.0,
    extra: str | None = None,
    rate_hz: float = 10.0,
) -> dict[str, Any]:
    """One run: nodes up, split into halves ``split_at`` s after the mesh formed, healed
    ``split_for`` s later. ``rx_threads`` 0 runs Zenoh's own runtime."""
    import tempfile

    from tools.partition.netns import Network

    names = [f"a{i + 1}" for i in range(agents)]
    network = Network(names)
    workdir = Path(tempfile.mkdtemp(prefix="swarmd-probe-"))
    network.setup()
    processes: dict[str, subprocess.Popen[bytes]] = {}
    seconds = split_at + split_for + after
    try:
        for index, name in enumerate(names):
            address = network.addresses[name]
            connect = [f"tcp/{network.addresses[o]}:{PORT}" for o in names[index + 1 :]]
            command = [
                *network.exec_prefix(name),
                sys.executable,
                "-m",
                "tools.partition.zenoh_probe",
                "node",
                "--name",
                name,
                "--listen",
                f"tcp/{address}:{PORT}",
                "--rate-hz",
                str(rate_hz),
                "--seconds",
                str(seconds + 5),
                "--out",
                str(workdir / f"{name}.json"),
                "--expect",
                str(agents),
            ]
            for endpoint in connect:
                command += ["--connect", endpoint]
            if extra:
                command += ["--zenoh", extra]
            log = (workdir / f"{name}.log").open("wb")
            processes[name] = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, env=node_environment(rx_threads)
            )
        started = time.time()
        # Python and Zenoh take seconds to start on a loaded machine: split a formed mesh.
        deadline = time.monotonic() + 60
        while not all((workdir / f"{n}.json.ready").exists() for n in names):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the probe mesh did not form within 60 s; logs in {workdir}")
            time.sleep(0.1)
        time.sleep(split_at)
        half = agents // 2
        groups = [names[:half], names[half:]]
        split_time = time.time()
        network.split(groups)
        time.sleep(split_for)
        heal_time = time.time()
        for firewall in network.firewalls.values():
            firewall.clear()
        time.sleep(after)
        for process in processes.values():
            process.terminate()
        for process in processes.values():
            process.wait(timeout=20)
        logs = {n: json.loads((workdir / f"{n}.json").read_text()) for n in names}
    finally:
        for process in processes.values():
            if process.poll() is None:
                process.kill()
        network.teardown()
    side = {n: 0 if n in groups[0] else 1 for n in names}
    # The first lease after the split is the detection itself; count from one second in.
    window = (split_time + 1.5, heal_time)
    same_side: dict[str, float] = {}
    for receiver in names:
        heard = [tuple(h) for h in logs[receiver]["heard"]]
        gaps = longest_silences(heard, *window)
        for source in names:
            if source != receiver and side[source] == side[receiver]:
                same_side[f"{source}>{receiver}"] = gaps.get(source, window[1] - window[0])
    heal_seen: dict[str, float | None] = {}
    for receiver in names:
        for source in names:
            if side[source] == side[receiver]:
                continue
            after_heal = [
                h[0] for h in logs[receiver]["heard"] if h[1] == source and h[0] > heal_time
            ]
            heal_seen[f"{source}>{receiver}"] = min(after_heal) - heal_time if after_heal else None
    return {
        "mesh_s": split_time - started - split_at,
        "same_side_silence_s": same_side,
        "heal_first_heard_s": heal_seen,
        "workdir": str(workdir),
    }


def format_probe(result: dict[str, Any]) -> str:
    """Two lines: the worst same-side silence with every pair's, and the heal."""
    silences = result["same_side_silence_s"]
    worst = max(silences.values(), default=0.0)
    heals = list(result["heal_first_heard_s"].values())
    heard = [v for v in heals if v is not None]
    pairs = "  ".join(f"{pair} {gap:.2f}" for pair, gap in sorted(silences.items()))
    healed = f"{max(heard):.2f} s" if heard else "-"
    missing = sum(v is None for v in heals)
    return (
        f"  same side: longest silence {worst:.2f} s ({pairs})\n"
        f"  after the heal: first heartbeat across within {healed}, {missing} pairs never"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.partition.zenoh_probe")
    sub = parser.add_subparsers(dest="command", required=True)
    node = sub.add_parser("node", help="one probe node (runs inside a namespace)")
    node.add_argument("--name", required=True)
    node.add_argument("--listen", action="append", default=[])
    node.add_argument("--connect", action="append", default=[])
    node.add_argument("--rate-hz", type=float, default=10.0)
    node.add_argument("--size", type=int, default=600)
    node.add_argument("--seconds", type=float, default=60.0)
    node.add_argument("--out", required=True)
    node.add_argument("--zenoh", default=None)
    node.add_argument("--expect", type=int, default=1, help="nodes to hear before ready")
    args = parser.parse_args(argv)
    return run_node(args)


if __name__ == "__main__":
    raise SystemExit(main())
