"""One process of `tools.bench.zenoh_floor`: a daemon's Zenoh session and traffic, no daemon.

It settles its process as ``swarmd run`` does (`swarmd.startup_env.prepare_process`, and the
parent starts it under ``python -OO`` as the daemon restarts itself), opens its session with
`swarmd.bus.open_session` (which runs `swarmd.zenoh_runtime.prepare` first) and declares
what a daemon declares (`swarmd.bus.SwarmBus`: the same subscriptions with the same
handlers, publishers, queryables, liveliness token and outbox). Its main thread then wakes
at `RATE_HZ` and does only what a daemon's shell does with the network:

- drains every inbox (`SwarmBus.drain`), counting what it takes by kind, and drops the
  queries that wait on its queryables unanswered (a daemon with empty books replies
  nothing: one reply per stored item);
- puts pre-made payloads of a daemon's sizes on the daemon's publishers, at its rates: its
  c_k every ``RATE_HZ / CK_PUBLISH_HZ``-th tick to all (`SwarmBus.ck_pub`), its state at
  `SYNC_HZ` to all (the fanout's sync publisher), and every tick on its near-cell publisher
  while a remote subscriber matches (`MatchWatch`, as `StateFanout` does) and on the
  operators' state key while one matches (nobody here);
- asks its peers for their books (`SwarmBus.ask_peers`: three gets) at start and every
  `--fetch-period` s, the daemon's `sync_period_s`.

It decodes nothing and computes nothing. The parent talks to it over stdin/stdout, one JSON
object a line: it prints ``{"linked": ...}`` once it has heard every peer's liveliness token
(and, with traffic, a c_k from each), and answers each ``mark`` line with its counters. End
of stdin (the parent gone) or SIGTERM ends it; it always closes its session.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import signal
import sys
import time
from types import FrameType
from typing import Any, TextIO

KINDS = ("ck", "state", "alive", "other")
"""What the member counts: c_k, states (sync and near), liveliness changes, the rest
(events, commands, zones, relays, replies)."""


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.zenoh_floor_member")
    parser.add_argument("--swarm", required=True)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--listen", required=True, help="endpoint, tcp/127.0.0.1:PORT")
    parser.add_argument("--connect", default="", help="endpoints to dial, comma-separated")
    parser.add_argument("--peers", type=int, required=True, help="peers to hear (N - 1)")
    parser.add_argument("--cell", required=True, help="near cell X,Y (NEAR_CELL units)")
    parser.add_argument("--lease-ms", type=int, required=True)
    parser.add_argument("--keep-alive", type=int, required=True)
    parser.add_argument("--transport", choices=("universal", "lowlatency"), required=True)
    parser.add_argument("--rx-threads", type=int, required=True)
    parser.add_argument("--ck-bytes", type=int, required=True)
    parser.add_argument("--state-bytes", type=int, required=True)
    parser.add_argument("--fetch-period", type=float, required=True, help="seconds")
    parser.add_argument("--no-traffic", action="store_true")
    return parser.parse_args(argv)


def say(out: TextIO, message: dict[str, Any]) -> None:
    out.write(json.dumps(message) + "\n")
    out.flush()


def run(args: argparse.Namespace) -> int:
    """The member's life: open, declare, loop until stdin ends or SIGTERM; 0 on a clean end."""
    from swarmd.startup_env import prepare_process

    prepare_process()  # before numpy and pydantic load, as `swarmd run` does
    import zenoh

    from protocol import keys
    from swarmd import defaults
    from swarmd.bus import SwarmBus, close_session, open_session
    from swarmd.config import ZenohConfig
    from swarmd.fanout import SYNC_HZ, MatchWatch

    config = ZenohConfig(
        listen=(args.listen,),
        connect=tuple(e for e in args.connect.split(",") if e),
        gossip=False,  # `tools.sim.fleet.mesh_zenoh(one_sided=True)`: each pair linked once
        lease_ms=args.lease_ms,
        keep_alive=args.keep_alive,
        transport=args.transport,
        rx_threads=args.rx_threads,
    )
    x, y = (int(v) for v in args.cell.split(","))
    traffic = not args.no_traffic
    rate = defaults.RATE_HZ
    ck_every = max(1, round(rate / defaults.CK_PUBLISH_HZ))
    sync_every = max(1, round(rate / SYNC_HZ))
    ck_payload = os.urandom(args.ck_bytes)
    state_payload = os.urandom(args.state_bytes)
    out = sys.stdout
    stop = False

    def on_term(signum: int, frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    session = open_session(config, args.swarm)
    bus: SwarmBus | None = None
    near_pub: Any = None
    near_match: MatchWatch | None = None
    try:
        bus = SwarmBus(session, args.swarm, args.agent)
        bus.state_sub.follow(((x + 0.5) * 0.1, (y + 0.5) * 0.1), 0.1)
        near_key = keys.near_key(args.swarm, args.agent, (x, y))
        near_pub = session.declare_publisher(
            near_key,
            congestion_control=zenoh.CongestionControl.DROP,
            allowed_destination=zenoh.Locality.REMOTE,
        )
        near_match = MatchWatch(near_pub)
        fanout = bus.fanout
        counts = dict.fromkeys(KINDS, 0)
        received_bytes = 0
        queries = 0
        heard_alive: set[str] = set()
        heard_ck: set[str] = set()
        linked = False
        sources = [
            (bus.alive_sub, "alive"),
            (bus.ck_sub, "ck"),
            (bus.state_sub, "state"),
            (bus.event_inbox, "other"),
            (bus.cmd_inbox, "other"),
        ]
        period = 1.0 / rate
        origin = time.monotonic()
        next_fetch = origin
        tick = 0
        stdin = sys.stdin
        while not stop:
            now = time.monotonic()
            for source, kind in sources:
                for inbound in bus.drain(source, 1 << 20):
                    counts[kind] += 1
                    received_bytes += len(inbound.payload)
                    if not linked and kind in ("alive", "ck"):
                        name = keys.parse_key(inbound.key, args.swarm).name
                        (heard_alive if kind == "alive" else heard_ck).add(name)
            for inbound in bus.replies.drain():
                counts["other"] += 1
                received_bytes += len(inbound.payload)
            for queryable, _limit in bus.waiting_queryables():
                while bus.next_query(queryable) is not None:
                    queries += 1  # dropped: Zenoh ends the query with no reply
            heard_all = len(heard_alive) >= args.peers
            if not linked and heard_all and (not traffic or len(heard_ck) >= args.peers):
                linked = True
                say(out, {"linked": True, "peers": len(heard_alive)})
            if traffic:
                with bus.batch(inline=True):
                    if tick % ck_every == 0:
                        bus.outbox.put(keys.ck_key(args.swarm, args.agent), ck_payload, bus.ck_pub)
                    if tick % sync_every == 0:
                        bus.outbox.put(fanout.sync_key, state_payload, fanout.sync_pub)
                    if near_match.matching(now):
                        bus.outbox.put(near_key, state_payload, near_pub)
                    if fanout.watch_match.matching(now):
                        bus.outbox.put(fanout.watch_key, state_payload, fanout.watch_pub)
                if now >= next_fetch:
                    bus.ask_peers()
                    next_fetch += args.fetch_period
            tick += 1
            deadline = origin + tick * period
            while not stop:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                try:
                    ready, _, _ = select.select([stdin], [], [], remaining)
                except InterruptedError:
                    continue
                if not ready:
                    break
                line = stdin.readline()
                if not line:  # the parent is gone
                    stop = True
                elif line.strip() == "mark":
                    say(
                        out,
                        {
                            "mark": {**counts, "bytes": received_bytes, "queries": queries},
                            "ticks": tick,
                            "outbox": {"sent": bus.outbox.sent_inline + bus.outbox.sent},
                        },
                    )
    finally:
        if near_match is not None:
            near_match.undeclare()
        if near_pub is not None:
            with contextlib.suppress(Exception):  # a closing session: nothing to undeclare
                near_pub.undeclare()
        if bus is not None:
            bus.undeclare()
        close_session(session)
    return 0


def main(argv: list[str]) -> int:
    return run(parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
