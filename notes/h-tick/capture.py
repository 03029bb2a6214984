"""Capture the planner's calls during a swarmctl run, for the planner bench and tests.

Usage: python notes/h-tick/capture.py OUT.pkl EVERY -- swarmctl-args...
Every EVERY-th call to `plan_motion` (as `swarmd.local_planning` calls it) is kept: its
arguments and its result, pickled to OUT.pkl.
"""

import pickle
import sys

import swarmd.local_planning as lp

out_path, every = sys.argv[1], int(sys.argv[2])
args = sys.argv[sys.argv.index("--") + 1 :]
calls: list[tuple[tuple, object]] = []
count = 0
original = lp.plan_motion


def capture(*a, **k):  # type: ignore[no-untyped-def]
    global count
    result = original(*a, **k)
    if count % every == 0:
        calls.append((a, result))
    count += 1
    return result


lp.plan_motion = capture
from tools.cli import main  # noqa: E402

try:  # main always ends with SystemExit
    main(args)
finally:
    with open(out_path, "wb") as f:
        pickle.dump(calls, f)
    print(f"kept {len(calls)} of {count} calls", file=sys.stderr)
