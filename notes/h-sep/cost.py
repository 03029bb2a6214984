# ruff: noqa: E501, SIM115
"""plan_motion thread CPU per call on the calls record.py captured (min of 5 passes):
`python notes/h-sep/cost.py` (the pickle at /tmp/h-sep/s7z.pkl); run with PYTHONPATH to
another tree for its planner."""

import os
import pickle
import time

from agents.local_planner import plan_motion

calls = [
    args
    for rows in pickle.load(open("/tmp/h-sep/s7z.pkl", "rb"))["calls"].values()
    for _, args, _ in rows
]
best = float("inf")
for _ in range(5):
    t = time.thread_time()
    for a in calls:
        plan_motion(*a)
    best = min(best, (time.thread_time() - t) / len(calls))
print(
    f"{len(calls)} calls, {best * 1e6:.0f} us per call (min of 5, thread CPU), load {os.getloadavg()}"
)
