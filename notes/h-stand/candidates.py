"""Each candidate of one recorded call, as the planner on disk scores it:
`python notes/h-stand/candidates.py OUT.pkl AGENT TIME [all]`.

A copy of `plan_motion` with its locals kept just before the choice (the source is not
changed: the function is compiled again from `inspect.getsource` with one added line).
Prints (v m/s, omega), lawful, penetration (m), static penetration, closeness, cost; the
lawful ones (or all with `all`), cheapest first.
"""

from __future__ import annotations

import inspect
import pickle
import sys
from typing import Any

import numpy as np

import agents.local_planner as lp

SCALE = 20.0
DEBUG: dict[str, Any] = {}


def debug_planner() -> Any:
    source = inspect.getsource(lp.plan_motion)
    marker = "    lawful = penetration <= 0.0\n"
    assert marker in source
    source = source.replace(marker, marker + "    _DEBUG.update(locals())\n")
    namespace = dict(vars(lp))
    namespace["_DEBUG"] = DEBUG
    exec(compile(source, lp.__file__, "exec"), namespace)
    return namespace["plan_motion"]


def show(args: tuple[Any, ...], every: bool = False) -> None:
    planner = debug_planner()
    DEBUG.clear()
    out = planner(*args)
    d = DEBUG
    print(
        f"chosen ({out.control[0] * SCALE:.2f},{out.control[1]:+.2f}) pen "
        f"{out.penetration * SCALE:.3f}; way out {d.get('way_out')}; urgency {d.get('urgency')}"
    )
    if not d:
        print("  (fast path: no scoring)")
        return
    order = np.argsort(np.where(d["penetration"] <= 0, d["cost"], d["cost"] + 1e6))
    for c in order:
        lawful = d["penetration"][c] <= 0
        if not (lawful or every):
            continue
        v, w = d["controls"][c]
        print(
            f"  ({v * SCALE:5.2f},{w:+.2f}) {'L' if lawful else '-'} pen "
            f"{d['penetration'][c] * SCALE:.3f} fixed {d['fixed'][c] * SCALE:.3f} close "
            f"{d['closeness'][c]:.2f} cost {d['cost'][c]:.3f}"
        )


if __name__ == "__main__":
    with open(sys.argv[1], "rb") as source:
        keep = pickle.load(source)
    agent, at = sys.argv[2], float(sys.argv[3])
    for key, rows in keep.items():
        if key[0] != agent:
            continue
        for now, args, _ in rows:
            if abs(now - at) < 0.05:
                show(args, len(sys.argv) > 4)
                break
