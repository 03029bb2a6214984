"""Capture the planner's calls while replaying recorded daemons' inputs (see capture.py).

Usage: python notes/h-tick/capture_replay.py OUT.pkl LOG.mcap...
"""

import pickle
import sys
from pathlib import Path

import swarmd.local_planning as lp
from swarmd.recorder import LogFile

calls: list[tuple[tuple, object]] = []
original = lp.plan_motion


def capture(*a, **k):  # type: ignore[no-untyped-def]
    result = original(*a, **k)
    calls.append((a, result))
    return result


lp.plan_motion = capture
for name in sys.argv[2:]:
    log = LogFile.open(Path(name))
    core = log.build_core()
    for entry in log.entries():
        if entry.is_input:
            core.feed(entry.decode_input()[1])
with open(sys.argv[1], "wb") as f:
    pickle.dump(calls, f)
print(f"kept {len(calls)} calls", file=sys.stderr)
