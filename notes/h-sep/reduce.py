# ruff: noqa: E501, B007
"""One recorded call (`record.py`'s pickle) rounded to cm (mm/s, mrad) and reduced to the
peers within R m, printed as a test writes it, with the choice of the planner on disk:
`python notes/h-sep/reduce.py OUT.pkl AGENT TIME R`."""

from __future__ import annotations

import math
import pickle
import sys

import agents.local_planner as lp

SCALE = 20.0
with open(sys.argv[1], "rb") as source:
    calls = pickle.load(source)["calls"]
agent, at, radius = sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
for now, args, _ in calls[agent]:
    if abs(now - at) < 0.05:
        break
name, s, vel, u, plan, world, limits, mins, stalled = args
m = lambda v: round(float(v) * SCALE, 2)  # noqa: E731
print(
    f"state ({m(s[0])}, {m(s[1])}, {round(float(s[2]), 3)}) velocity ({round(vel[0] * SCALE, 3)}, {round(vel[1] * SCALE, 3)}) desired ({round(u[0] * SCALE, 3)}, {round(float(u[1]), 3)}) stalled {stalled}"
)
print("plan", [(m(x), m(y)) for x, y in plan])
peers = []
for p in world.peers:
    gap = math.hypot(p.position[0] - s[0], p.position[1] - s[1]) * SCALE
    if gap < radius:
        print(
            f"peer {p.agent} pos ({m(p.position[0])}, {m(p.position[1])}) vel ({round(p.velocity[0] * SCALE, 3)}, {round(p.velocity[1] * SCALE, 3)}) age {round(p.age, 2)} path_age {round(p.path_age, 2)}"
        )
        print("  path", None if p.path is None else [(m(x), m(y)) for x, y in p.path])
        peers.append(p)
print("zones", [z.tolist() for z in world.zones])
reduced = lp.World(world.lengths, world.zones, tuple(peers))
out = lp.plan_motion(name, s, vel, u, plan, reduced, limits, mins, stalled)
print("choice", out.control[0] * SCALE, out.control[1], "pen", out.penetration * SCALE)
