"""One robot's recorded calls (`record.py`'s pickle), metres: time, position, heading, stall,
the recorded choice, the controller's control, penetration, and the peers within 3.5 m
(id, `*` = this robot yields to it, gap / bearing / speed / age / path age):
`python notes/h-sep/replay.py OUT.pkl AGENT [FROM TO]`."""

from __future__ import annotations

import math
import pickle
import sys

import agents.local_planner as lp

SCALE = 20.0
with open(sys.argv[1], "rb") as source:
    calls = pickle.load(source)["calls"]
agent = sys.argv[2]
t_from = float(sys.argv[3]) if len(sys.argv) > 3 else -1.0
t_to = float(sys.argv[4]) if len(sys.argv) > 4 else 1e9
for now, args, local in calls[agent]:
    if not t_from <= now <= t_to:
        continue
    name, s, vel, u, plan, world, limits, mins, stalled = args
    again = lp.plan_motion(*args)
    peers = []
    for p in world.peers:
        px = p.position[0] + p.age * p.velocity[0]
        py = p.position[1] + p.age * p.velocity[1]
        gap = math.hypot(px - s[0], py - s[1]) * SCALE
        if gap < 3.5:
            bearing = math.atan2(py - s[1], px - s[0])
            sp = math.hypot(*p.velocity) * SCALE
            mark = "*" if lp.yields_to(name, p.agent) else ""
            peers.append(
                f"{p.agent}{mark}@{gap:.2f}/{bearing:+.2f}/{sp:.2f}/a{p.age:.2f}/pa{p.path_age:.2f}"
            )
    print(
        f"{now:6.1f} ({s[0] * SCALE:5.2f},{s[1] * SCALE:5.2f}) h{s[2]:+.2f} st{stalled:3.1f} "
        f"rec({local.control[0] * SCALE:.2f},{local.control[1]:+.2f}) "
        f"new({again.control[0] * SCALE:.2f},{again.control[1]:+.2f}) "
        f"u({u[0] * SCALE:.2f},{u[1]:+.2f}) pen {local.penetration * SCALE:.3f} | {' '.join(peers)}"
    )
