"""Run one ground seed (the bench's own run) and record every planner call around each
stationary episode: `python notes/h-stand/record.py SEED zones|nozones OUT.pkl [DURATION]`.

Prints `explain_run`'s lines (each episode: robot, where, the walls, the robots near, its
calls), then pickles {agent: [(now, args of LocalPlanning.plan's plan_motion call, the
LocalPlan chosen)]} for the calls from 4 s before to 8 s after each episode's start: the
inputs a replay (`replay.py`) passes to `plan_motion` as they were.
"""

from __future__ import annotations

import pickle
import sys
from collections import deque
from typing import Any

import numpy as np

import swarmd.local_planning as lp
from tools.bench import ground as g

seed, zones, out = int(sys.argv[1]), sys.argv[2] == "zones", sys.argv[3]
duration = float(sys.argv[4]) if len(sys.argv) > 4 else 300.0

calls: dict[str, list[tuple[float, tuple[Any, ...], Any]]] = {}
original_plan = lp.LocalPlanning.plan
original_motion = lp.plan_motion
last_args: dict[str, tuple[Any, ...]] = {}


def plan(self: lp.LocalPlanning, state, velocity, control, plan_positions, zones_, now):  # type: ignore[no-untyped-def]
    if not self.enabled:
        return None
    world = lp.World(self.settings.workspace.lengths, zones_, self.motion.peers(now))
    min_speed = float(getattr(self.settings.dynamics, "min_speed", 0.0))
    here = np.asarray(state, dtype=np.float64).reshape(-1)
    # stalled_for is stateful: compute it once here and hand the same inputs on.
    clock = getattr(self, "_stall", None)
    saved = list(clock._starts) if clock is not None else getattr(self, "_anchor", None)
    stalled = self.stalled_for((float(here[0]), float(here[1])), now)
    if clock is not None:
        clock._starts = saved
    else:
        self._anchor = saved
    args = (
        self.settings.agent,
        np.array(state, dtype=np.float64),
        tuple(velocity),
        np.array(control, dtype=np.float64),
        np.array(plan_positions, dtype=np.float64),
        world,
        self.limits,
        min_speed,
        stalled,
    )
    local = original_plan(self, state, velocity, control, plan_positions, zones_, now)
    calls.setdefault(self.settings.agent, deque(maxlen=3200)).append((now, args, local))
    return local


lp.LocalPlanning.plan = plan  # type: ignore[method-assign]
lines = g.explain_run((seed, zones, 12, duration, 1.5))
print("\n".join(lines), flush=True)
keep: dict[tuple[str, float], list[tuple[float, tuple[Any, ...], Any]]] = {}
for line in lines:
    if line.strip().startswith("stationary"):
        parts = line.split()
        agent, t0 = parts[1], float(parts[3])
        keep[(agent, t0)] = [c for c in calls[agent] if t0 - 4.0 <= c[0] <= t0 + 8.0]
with open(out, "wb") as f:
    pickle.dump(keep, f)
print("saved", {k: len(v) for k, v in keep.items()}, flush=True)
