"""Replay one robot's recorded planner calls (`record.py`'s pickle) through the planner on
disk: `python notes/h-stand/replay.py OUT.pkl AGENT [FROM TO]`.

One line per call, metres: time, position, heading, stall count, the recorded choice
(v m/s, omega), the replayed choice, the way out (rad) and its size, the penetration, the
walls within 2 m, the zones' signed distance within 2 m, the peers within 3.5 m (id, gap,
bearing rad, whether this robot yields to it).
"""

from __future__ import annotations

import math
import pickle
import sys

import numpy as np

import agents.local_planner as lp
from agents.planner_geometry import polygon_signed_distance

SCALE = 20.0
captured: list[np.ndarray] = []
original_escape = lp.escape_direction


def escape(*args, **kwargs):  # type: ignore[no-untyped-def]
    out = original_escape(*args, **kwargs)
    captured.append(out)
    return out


lp.escape_direction = escape  # type: ignore[assignment]

with open(sys.argv[1], "rb") as source:
    keep = pickle.load(source)
agent = sys.argv[2]
t_from = float(sys.argv[3]) if len(sys.argv) > 3 else -1.0
t_to = float(sys.argv[4]) if len(sys.argv) > 4 else 1e9
for key, rows in keep.items():
    if key[0] != agent:
        continue
    print("episode", key)
    for now, args, local in rows:
        if not t_from <= now <= t_to:
            continue
        name, s, vel, u, plan, world, limits, mins, stalled = args
        captured.clear()
        again = lp.plan_motion(name, s, vel, u, plan, world, limits, mins, stalled)
        way = captured[-1] if captured else np.zeros(2)
        x, y = s[0] * SCALE, s[1] * SCALE
        walls = {"W": x, "E": 20 - x, "S": y, "N": 20 - y}
        wall_text = " ".join(f"{k}{v:.2f}" for k, v in walls.items() if v < 2.0)
        zone_text = " ".join(
            f"Z{i}:{polygon_signed_distance(s[None, :2], z)[0] * SCALE:.2f}"
            for i, z in enumerate(world.zones)
            if polygon_signed_distance(s[None, :2], z)[0] * SCALE < 2.0
        )
        peers = []
        for p in world.peers:
            px = p.position[0] + p.age * p.velocity[0]
            py = p.position[1] + p.age * p.velocity[1]
            gap = math.hypot(px - s[0], py - s[1]) * SCALE
            if gap < 3.5:
                bearing = math.atan2(py - s[1], px - s[0])
                sp = math.hypot(*p.velocity) * SCALE
                mark = "*" if lp.yields_to(name, p.agent) else ""
                peers.append(f"{p.agent}{mark}@{gap:.2f}/{bearing:+.2f}/{sp:.2f}")
        print(
            f"{now:6.1f} ({x:5.2f},{y:5.2f}) h{s[2]:+.2f} st{stalled:3.1f} "
            f"rec({local.control[0] * SCALE:.2f},{local.control[1]:+.2f}) "
            f"new({again.control[0] * SCALE:.2f},{again.control[1]:+.2f}) "
            f"u({u[0] * SCALE:.2f},{u[1]:+.2f}) "
            f"way {math.atan2(way[1], way[0]):+.2f}|{np.linalg.norm(way):.2f} "
            f"pen {local.penetration * SCALE:.3f} {wall_text} {zone_text} | {' '.join(peers)}"
        )
