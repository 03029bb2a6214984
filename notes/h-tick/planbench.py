"""Planner bench: replay captured `plan_motion` calls (capture*.py) and time them.

Usage: python notes/h-tick/planbench.py CALLS.pkl [REPEATS] [profile]
Prints thread CPU per call (min over repeats) of `plan_motion` and, when the tree has
`agents.planner_open`, of the shortcut then `plan_motion`; checks both against the capture.
"""

import cProfile
import pickle
import pstats
import sys
import time

import numpy as np

from agents.local_planner import plan_motion

with open(sys.argv[1], "rb") as file:
    calls = pickle.load(file)
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3


def same(a, b) -> bool:  # type: ignore[no-untyped-def]
    return (
        np.array_equal(a.control, b.control)
        and np.array_equal(a.path, b.path)
        and a.intervened == b.intervened
        and a.penetration == b.penetration
        and a.yielded == b.yielded
    )


def bench(fn) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeats):
        t0 = time.thread_time_ns()
        for args, _ in calls:
            fn(*args)
        best = min(best, (time.thread_time_ns() - t0) / 1000.0 / len(calls))
    return best


bad = sum(not same(plan_motion(*a), r) for a, r in calls)
print(f"{len(calls)} calls, {bad} differ from the capture")
world = calls[0][0][5]
print("peers per call", np.mean([len(a[5].peers) for a, _ in calls]), "zones", len(world.zones))
print(f"plan_motion {bench(plan_motion):8.1f} us/call")
try:
    from agents.planner_open import plan_in_the_open
except ImportError:  # the base tree has no shortcut
    plan_in_the_open = None


def plan_fast(*args):  # type: ignore[no-untyped-def]
    return plan_in_the_open(*args) or plan_motion(*args)


if plan_in_the_open is not None:
    bad = sum(not same(plan_fast(*a), r) for a, r in calls)
    print(f"plan_fast: {bad} differ")
    print(f"plan_fast   {bench(plan_fast):8.1f} us/call")
if "profile" in sys.argv:
    prof = cProfile.Profile()
    prof.enable()
    for args, _ in calls:
        plan_motion(*args)
    prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(25)
