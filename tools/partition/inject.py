"""An operator standing next to one robot: publish one message from inside its namespace.

Run as `ip netns exec <agent-ns> python -m tools.partition.inject ...`. With `--socket` it
hands the message to that robot's local ingress socket (as the robot's own perception or a
tablet plugged into it would) and the robot relays it. Otherwise it dials every agent;
the namespace's packet filters decide which it reaches, exactly as they do for the robot
there. It waits until it sees the liveliness tokens of the agents named by `--expect`
(so the message has somewhere to go), puts with BLOCK congestion control, and prints one JSON
line `{"t": <monotonic time of the put>, "reached": [...]}`; exit 3 if no expected agent
showed up within `--timeout`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import zenoh

from protocol import keys
from swarmd.ingress import send
from tools.partition.observer import session_config
from tools.zenoh_session import open_zenoh


def visible_agents(session: zenoh.Session, swarm: str) -> set[str]:
    names = set()
    for reply in session.liveliness().get(keys.all_alive(swarm), timeout=0.5):
        if reply.ok is not None:
            try:
                names.add(keys.parse_key(str(reply.ok.key_expr), swarm).name)
            except ValueError:
                continue
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools.partition.inject")
    parser.add_argument("--swarm", required=True)
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--expect", default="", help="Comma-separated agents to wait for.")
    parser.add_argument("--key", required=True)
    parser.add_argument("--payload", required=True, help="Hex-encoded bytes.")
    parser.add_argument("--timeout", type=float, default=8.0)
    parser.add_argument("--lease-ms", type=int, default=1000)
    parser.add_argument("--zenoh", default=None, help="JSON merged over the session config.")
    parser.add_argument(
        "--socket", default=None, help="Hand the message to this robot's ingress socket."
    )
    args = parser.parse_args(argv)
    expect = {a for a in args.expect.split(",") if a}
    payload = bytes.fromhex(args.payload)
    if args.socket is not None:
        # A robot's own perception reporting what it found: no new Zenoh link needed.
        sent = time.monotonic()
        try:
            send(Path(args.socket), args.key, payload)
        except OSError as err:
            print(json.dumps({"t": None, "reached": [], "error": str(err)}), flush=True)
            return 3
        print(json.dumps({"t": sent, "reached": sorted(expect)}), flush=True)
        return 0
    config = session_config(["tcp/127.0.0.1:0"], args.connect, args.lease_ms, args.zenoh)
    with open_zenoh(config) as session:
        deadline = time.monotonic() + args.timeout
        seen: set[str] = set()
        while time.monotonic() < deadline:
            seen = visible_agents(session, args.swarm)
            if expect <= seen:
                break
            time.sleep(0.1)
        if not seen & expect:
            print(json.dumps({"t": None, "reached": sorted(seen)}), flush=True)
            return 3
        # A token is visible a moment before the matching subscriber declarations settle.
        time.sleep(0.2)
        sent = time.monotonic()
        # Repeated, because a token is visible a moment before every subscriber declaration
        # has settled; agents take a duplicate as a duplicate (neither new nor rejected).
        for _ in range(3):
            session.put(args.key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            time.sleep(0.3)
    print(json.dumps({"t": sent, "reached": sorted(seen & expect) or sorted(seen)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
