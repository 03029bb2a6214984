"""Old (round 5's frozen copy, tests/planner_reference.py) against the tree's `plan_motion`
on captured calls: thread CPU us per call, interleaved, min over repeats, split by answer.

Usage: python notes/h-tick/planbench2.py CALLS.pkl [REPEATS]   (from the worktree root)
"""

import os
import pickle
import sys
import time

sys.path.insert(0, "tests")
from planner_reference import reference_plan_motion

from agents.local_planner import plan_motion

with open(sys.argv[1], "rb") as file:
    calls = [a for a, _ in pickle.load(file)]
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
clear = [not reference_plan_motion(*a).intervened for a in calls]
print(f"{len(calls)} calls, {sum(clear)} kept the controller's control; load {os.getloadavg()}")
best: dict[tuple[str, bool], float] = {}
for _ in range(repeats):
    for name, fn in (("old", reference_plan_motion), ("new", plan_motion)):
        total = {True: 0, False: 0}
        for args, kind in zip(calls, clear, strict=True):
            t0 = time.thread_time_ns()
            fn(*args)
            total[kind] += time.thread_time_ns() - t0
        for kind in (True, False):
            n = sum(c == kind for c in clear)
            key = (name, kind)
            best[key] = min(best.get(key, 1e18), total[kind] / 1000 / max(n, 1))
        all_ = (total[True] + total[False]) / 1000 / len(calls)
        best[(name, "all")] = min(best.get((name, "all"), 1e18), all_)
for name in ("old", "new"):
    print(
        f"{name}: all {best[(name, 'all')]:7.1f} us/call, kept {best[(name, True)]:7.1f},"
        f" changed {best[(name, False)]:7.1f}"
    )
print(f"new/old {best[('new', 'all')] / best[('old', 'all')]:.3f}; load {os.getloadavg()}")
