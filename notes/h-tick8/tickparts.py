"""Thread CPU of the tick's pieces during the replay (us per tick, min of 3), wrappers on
named callables (outermost only)."""

import functools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

T = {}
clock = time.thread_time_ns
active = set()


def wrap(owner, name, label):
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def timed(*a, **k):
        if label in active:
            return fn(*a, **k)
        active.add(label)
        t0 = clock()
        try:
            return fn(*a, **k)
        finally:
            T[label] = T.get(label, 0) + clock() - t0
            active.discard(label)

    setattr(owner, name, timed)
    return timed


def install():
    from agents import basis, ergodic, stats, swarm_sum
    from protocol import models
    from swarmd import control_step, core, gossip, local_planning

    wrap(core.AgentCore, "_tick", "_tick")
    wrap(control_step.ControlStep, "tick", "ControlStep.tick")
    wrap(local_planning.LocalPlanning, "plan", "plan")
    wrap(ergodic.ErgodicController, "step", "controller")
    wrap(control_step.ControlStep, "_vehicle_command", "_vehicle_command")
    wrap(control_step.ControlStep, "_update_statistics", "_update_statistics")
    wrap(control_step.ControlStep, "swarm_statistics", "swarm_statistics")
    wrap(control_step.ControlStep, "_peers_ahead", "_peers_ahead")
    control_step.ergodic_metric = wrap(basis, "ergodic_metric", "ergodic_metric")
    wrap(models.AgentState, "__init__", "AgentState()")
    wrap(models.VehicleInfo, "__init__", "VehicleInfo()")
    wrap(models.CkUpdate, "from_array", "CkUpdate.from_array")
    wrap(models.CkUpdate, "model_validate", "CkUpdate.model_validate")
    wrap(gossip.Gossip, "digest", "digest")
    wrap(gossip.Gossip, "_sync_due", "_sync_due")
    wrap(swarm_sum.SwarmSum, "advance", "sum.advance")
    wrap(stats.TimeAverage, "coefficients", "stats.coefficients")
    wrap(core.AgentCore, "planner_zones", "planner_zones")


def run(data):
    from swarmd.inputs import Tick

    core = data["log"].build_core()
    T.clear()
    ticks = 0
    for item in data["inputs"]:
        core.feed(item)
        ticks += type(item) is Tick
    return {k: v / ticks / 1e3 for k, v in T.items()}


install()
data = load_log(sys.argv[1])
best = {}
for _ in range(3):
    r = run(data)
    best = {k: min(best.get(k, 1e9), v) for k, v in r.items()}
print(" ".join(f"{k} {v:.1f}" for k, v in sorted(best.items(), key=lambda kv: -kv[1])))
