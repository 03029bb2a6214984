"""The harness's ears: a Zenoh session in the hub namespace printing every state as JSON lines.

Run as its own process (`ip netns exec <hub> python -m tools.partition.observer ...`) because
a Zenoh session must not be opened in a process that forks afterwards, and because it has to
live in the hub namespace. Every line carries `t`, the receive time on CLOCK_MONOTONIC, which
all namespaces share, so the harness can line samples up with the faults it applied.

Lines: `{"ready": true}` once, then `{"t", "kind": "state", "agent", ...}` and
`{"t", "kind": "alive", "agent", "up"}`. SIGTERM or a closed stdout ends it.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from types import FrameType
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.models import AgentState
from swarmd.bus import link_tx, merge_config, unicast_timeouts
from tools.zenoh_session import open_zenoh


def state_record(state: AgentState, now: float) -> dict[str, Any]:
    return {
        "t": now,
        "sent": state.time,
        "kind": "state",
        "agent": state.agent,
        "seq": state.seq,
        "peers": list(state.peers),
        "events_known": state.events_known,
        "command_id": state.command_id,
        "phi_revision": state.phi_revision,
        "metric": state.metric,
        "ticks": state.loop.ticks,
        "overruns": state.loop.overruns,
        "rejected": state.loop.rejected,
        "position": list(state.position),
    }


def session_config(
    listen: list[str], connect: list[str], lease_ms: int, extra: str | None = None
) -> dict[str, Any]:
    """The harness's sessions: peers like the daemons, with the scenario's overrides."""
    config: dict[str, Any] = {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {
            "endpoints": connect,
            "retry": {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2},
        },
        # Gossip would advertise this session to the agents; it dials them all itself.
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # The same lease as the agents: asymmetric leases were measured to break recovery.
        "transport": {"link": {"tx": link_tx(lease_ms, 4)}, "unicast": unicast_timeouts()},
    }
    if extra:
        merge_config(config, json.loads(extra))
    return config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools.partition.observer")
    parser.add_argument("--swarm", required=True)
    parser.add_argument("--listen", action="append", default=[])
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--lease-ms", type=int, default=1000)
    parser.add_argument("--zenoh", default=None, help="JSON merged over the session config.")
    args = parser.parse_args(argv)

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    config = session_config(args.listen, args.connect, args.lease_ms, args.zenoh)
    out = sys.stdout
    with open_zenoh(config) as session:
        states = session.declare_subscriber(
            keys.all_state(args.swarm), zenoh.handlers.RingChannel(8192)
        )
        alive = session.liveliness().declare_subscriber(
            keys.all_alive(args.swarm), zenoh.handlers.RingChannel(1024), history=True
        )
        try:
            out.write(json.dumps({"ready": True}) + "\n")
            out.flush()
            while not stop.is_set():
                lines = []
                while (sample := states.try_recv()) is not None:
                    now = time.monotonic()
                    try:
                        state = codec.decode(sample.payload.to_bytes(), AgentState)
                    except codec.DecodeError:
                        continue
                    lines.append(json.dumps(state_record(state, now)))
                while (sample := alive.try_recv()) is not None:
                    try:
                        name = keys.parse_key(str(sample.key_expr), args.swarm).name
                    except ValueError:
                        continue
                    lines.append(
                        json.dumps(
                            {
                                "t": time.monotonic(),
                                "kind": "alive",
                                "agent": name,
                                "up": sample.kind != zenoh.SampleKind.DELETE,
                            }
                        )
                    )
                if lines:
                    out.write("\n".join(lines) + "\n")
                    out.flush()
                else:
                    stop.wait(0.01)
        except BrokenPipeError:
            pass
        finally:
            alive.undeclare()
            states.undeclare()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
