# ruff: noqa: E501
"""Each candidate of one recorded call (`record.py`'s pickle), as the planner on disk scores
it: `python notes/h-sep/candidates.py OUT.pkl AGENT TIME`. (v m/s, omega), lawful, pen,
fixed (edges, zones), firm (and where peers stop), faster, closeness, cost; then each
hazard column's need, clearance now and the chosen candidate's least clearance (m)."""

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
    marker = "    chosen = controls[best].copy()\n    return LocalPlan(\n        control=chosen,\n        path=positions"
    assert marker in source
    source = source.replace(marker, "    _DEBUG.update(locals())\n" + marker)
    namespace = dict(vars(lp))
    namespace["_DEBUG"] = DEBUG
    exec(compile(source, lp.__file__, "exec"), namespace)
    return namespace["plan_motion"]


def show(args: tuple[Any, ...]) -> None:
    planner = debug_planner()
    DEBUG.clear()
    out = planner(*args)
    d = DEBUG
    print(
        f"chosen ({out.control[0] * SCALE:.2f},{out.control[1]:+.2f}) pen {out.penetration * SCALE:.3f}"
    )
    if not d:
        print("  (fast path)")
        return
    faster = d.get("faster", np.zeros(len(d["controls"]), bool))
    order = np.lexsort((d["cost"], d["penetration"], d["firm_pen"], faster, d["fixed"]))
    for c in order:
        v, w = d["controls"][c]
        print(
            f"  {c:2d} ({v * SCALE:5.2f},{w:+.2f}) {'L' if d['penetration'][c] <= 0 else '-'} pen "
            f"{d['penetration'][c] * SCALE:.3f} fixed {d['fixed'][c] * SCALE:.3f} firm "
            f"{d['firm_pen'][c] * SCALE:.3f} faster {int(faster[c])} close {d['closeness'][c]:.2f} cost {d['cost'][c]:.3f}"
        )
    t = d["table"]
    best = d["best"]
    print("columns: groups", t.groups, "statics", t.statics, "firm", t.firm)
    for q in range(len(t.needed)):
        print(
            f"  col {q}: need {t.needed[q] * SCALE:.3f} now {t.now[q] * SCALE:.3f} chosen least {t.closest[best, q] * SCALE:.3f}"
        )


if __name__ == "__main__":
    with open(sys.argv[1], "rb") as source:
        calls = pickle.load(source)["calls"]
    agent, at = sys.argv[2], float(sys.argv[3])
    for now, args, _ in calls[agent]:
        if abs(now - at) < 0.05:
            show(args)
            break
