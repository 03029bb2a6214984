"""Write tests/agents/planner_bus_calls.json.gz: a sample of captured planner calls (the
arguments only, as JSON: floats round-trip exactly) from the bus capture and a ground run
with zones. Reads captures from before PeerMotion was a named tuple (convert_capture.py).

Usage: python notes/h-tick/planner_fixture.py BUS.pkl ZONES.pkl
(run in round 6 on /tmp/tick-cap-bus.pkl and /tmp/stall/d8zones.pkl)
"""

import gzip
import json
import pickle
import sys

import numpy as np

LIMITS = (
    "speed",
    "turn_rate",
    "decel",
    "radius",
    "separation",
    "margin",
    "yield_margin",
    "skid_steer",
    "horizon",
    "dt",
)


def arr(a):  # type: ignore[no-untyped-def]
    return None if a is None else np.asarray(a, dtype=np.float64).tolist()


def peer(p):  # type: ignore[no-untyped-def]
    return {
        "agent": p.agent,
        "position": [float(v) for v in p.position],
        "velocity": [float(v) for v in p.velocity],
        "age": float(p.age),
        "path": arr(p.path),
        "path_dt": float(p.path_dt),
        "path_age": float(p.path_age),
    }


def enc(agent, state, velocity, desired, plan, world, limits, min_speed, stalled):  # type: ignore[no-untyped-def]
    return {
        "agent": agent,
        "state": arr(state),
        "velocity": [float(v) for v in velocity],
        "desired": arr(desired),
        "plan": arr(plan),
        "lengths": [float(v) for v in world.lengths],
        "zones": [arr(z) for z in world.zones],
        "peers": [peer(p) for p in world.peers],
        "limits": {k: getattr(limits, k) for k in LIMITS},
        "min_speed": float(min_speed),
        "stalled": float(stalled),
    }


with open(sys.argv[1], "rb") as file:
    bus = pickle.load(file)
out = [enc(*args) for args, _ in bus[::10]]
with open(sys.argv[2], "rb") as file:
    zoned = pickle.load(file)  # {(agent, ...): [(now, args without the agent, call), ...]}
for key, entries in zoned.items():
    out += [enc(key[0], *entry[1]) for entry in entries[::12]]
with gzip.open("tests/agents/planner_bus_calls.json.gz", "wt") as f:
    json.dump(out, f, separators=(",", ":"))
print(len(out), "calls")
