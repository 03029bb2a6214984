"""One recorded call, in metres, rounded and reduced to the peers within R m, as a test
would write it: `python notes/h-stand/reduce.py OUT.pkl AGENT TIME R [STALLED]`.

Prints the peers (`_recorded_peer` rows: position, velocity, path), the plan, the state,
and the choice of the full call, of the reduced one, and (with STALLED) of the reduced one
with that stall count instead of the recorded one.
"""

from __future__ import annotations

import math
import pickle
import sys

import numpy as np

from agents.local_planner import PeerMotion, PlannerLimits, World, plan_motion

SC = 20.0
LIMITS = PlannerLimits(
    speed=1.5, turn_rate=0.8, decel=1.2, radius=0.3, separation=1.0, margin=0.1, yield_margin=0.3
)

with open(sys.argv[1], "rb") as source:
    keep = pickle.load(source)
agent, at, within = sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
override = float(sys.argv[5]) if len(sys.argv) > 5 else None
for key, rows in keep.items():
    if key[0] != agent:
        continue
    for now, args, _ in rows:
        if abs(now - at) > 0.05:
            continue
        name, s, vel, u, plan, world, limits, mins, stalled = args
        peers = []
        for p in world.peers:
            if math.hypot(p.position[0] - s[0], p.position[1] - s[1]) * SC >= within:
                continue
            pos = [round(float(c) * SC, 2) for c in p.position]
            v = [round(float(c) * SC, 2) for c in p.velocity]
            path = None if p.path is None else np.round(p.path * SC, 2)
            print(f"peer {p.agent} {pos} {v} age {p.age:.2f} path_age {p.path_age:.2f}")
            print("  path", None if path is None else path.tolist())
            peers.append(PeerMotion(p.agent, tuple(pos), tuple(v), 0.1, path, 0.1, 0.3))
        state = np.array([round(s[0] * SC, 2), round(s[1] * SC, 2), round(float(s[2]), 2)])
        desired = np.array([round(u[0] * SC, 2), round(float(u[1]), 2)])
        planned = np.round(plan * SC, 2)
        print("state", state.tolist(), "velocity", [round(c * SC, 2) for c in vel])
        print("desired", desired.tolist(), "stalled", round(stalled, 1))
        print("plan", planned.tolist())
        zones = tuple(z * SC for z in world.zones)
        full = plan_motion(name, s, vel, u, plan, world, limits, mins, stalled)
        print("full    ->", [round(full.control[0] * SC, 3), round(float(full.control[1]), 3)])
        vel_m = (round(vel[0] * SC, 2), round(vel[1] * SC, 2))
        for count in [round(stalled, 1)] + ([override] if override is not None else []):
            small = plan_motion(
                name,
                state,
                vel_m,
                desired,
                planned,
                World((20.0, 20.0), zones, tuple(peers)),
                LIMITS,
                0.0,
                count,
            )
            print(
                f"reduced stalled {count} ->",
                np.round(small.control, 3).tolist(),
                "pen",
                round(small.penetration, 3),
            )
        break
