"""Run one ground seed (the bench's `explain_run`) and record every planner call of every
robot around the first moments two robots come closer than the separation:
`python notes/h-sep/record.py SEED zones|nozones OUT.pkl [DURATION]`.

Each robot's calls are kept in a ring of the last 8 s; when a call sees a peer (its state
moved on by its age) closer than `min_separation_m`, every ring is copied and the calls go
on being kept for 4 s. Pickles {"calls": {agent: [(now, plan_motion args, LocalPlan)]},
"tracks": {agent: (T, 3) t, x, y units}, "lines": explain_run's lines}.
"""

from __future__ import annotations

import math
import pickle
import sys
from collections import deque
from typing import Any

import numpy as np

import swarmd.local_planning as lp
from tools.bench import ground as g

seed, zones, out = int(sys.argv[1]), sys.argv[2] == "zones", sys.argv[3]
duration = float(sys.argv[4]) if len(sys.argv) > 4 else 300.0
SCALE = 1.0 / g.FIELD_M

rings: dict[str, deque[tuple[float, tuple[Any, ...], Any]]] = {}
kept: dict[str, list[tuple[float, tuple[Any, ...], Any]]] = {}
state = {"until": -1.0, "triggers": 0}
original_plan = lp.LocalPlanning.plan


def plan(self: lp.LocalPlanning, st, velocity, control, plan_positions, zones_, now):  # type: ignore[no-untyped-def]
    if not self.enabled:
        return None
    world = lp.World(self.settings.workspace.lengths, zones_, self.motion.peers(now))
    min_speed = float(getattr(self.settings.dynamics, "min_speed", 0.0))
    here = np.asarray(st, dtype=np.float64).reshape(-1)
    clock = self._stall
    saved = list(clock._starts)
    stalled = self.stalled_for((float(here[0]), float(here[1])), now)
    clock._starts = saved
    args = (
        self.settings.agent,
        np.array(st, dtype=np.float64),
        tuple(velocity),
        np.array(control, dtype=np.float64),
        np.array(plan_positions, dtype=np.float64),
        world,
        self.limits,
        min_speed,
        stalled,
    )
    local = original_plan(self, st, velocity, control, plan_positions, zones_, now)
    agent = self.settings.agent
    row = (now, args, local)
    rings.setdefault(agent, deque(maxlen=80)).append(row)
    if now <= state["until"]:
        kept.setdefault(agent, []).append(row)
    elif state["triggers"] < 3:
        for p in world.peers:
            px = p.position[0] + p.age * p.velocity[0]
            py = p.position[1] + p.age * p.velocity[1]
            if math.hypot(px - here[0], py - here[1]) < g.MIN_SEPARATION_M * SCALE:
                state["triggers"] += 1
                state["until"] = now + 4.0
                print(f"trigger {now:.1f} {agent}-{p.agent}", flush=True)
                for a, ring in rings.items():
                    have = {r[0] for r in kept.get(a, [])}
                    kept.setdefault(a, []).extend(r for r in ring if r[0] not in have)
                break
    return local


lp.LocalPlanning.plan = plan  # type: ignore[method-assign]
lines = g.explain_run((seed, zones, 12, duration, 1.5))
print("\n".join(lines), flush=True)
with open(out, "wb") as f:
    pickle.dump({"calls": {a: sorted(r, key=lambda x: x[0]) for a, r in kept.items()}}, f)
print("saved", {k: len(v) for k, v in kept.items()}, flush=True)
