# ruff: noqa: E501, B023, SIM115
import pickle

import numpy as np

import agents.local_planner as lp

calls = pickle.load(open("/tmp/h-sep/s7z.pkl", "rb"))["calls"]
tr = {round(now, 1): args[1][:2] for now, args, _ in calls["r11"]}
for now, args, local in calls["r09"]:
    if not 2.4 <= now <= 3.7:
        continue
    name, s, vel, u, plan, world, limits, mins, st = args
    peers = tuple(p for p in world.peers if p.agent == "r11")
    red = lp.World(world.lengths, world.zones, peers)
    new = lp.plan_motion(*args)
    newr = lp.plan_motion(name, s, vel, u, plan, red, limits, mins, st)
    fut = np.array([tr.get(round(now + 0.1 * (k + 1), 1), [np.nan, np.nan]) for k in range(20)])

    def d(path):
        return np.nanmin(np.linalg.norm(path - fut, axis=1)) * 20

    print(
        f"{now:.1f} old {local.control[0] * 20:.2f},{local.control[1]:+.2f} d {d(local.path):.2f} | new {new.control[0] * 20:.2f},{new.control[1]:+.2f} d {d(new.path):.2f} pen {new.penetration * 20:.2f} | reduced {newr.control[0] * 20:.2f},{newr.control[1]:+.2f} d {d(newr.path):.2f} pen {newr.penetration * 20:.2f}"
    )
