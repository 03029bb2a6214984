"""In-process replay bench: feed a recorded daemon's inputs through a fresh core and print
thread CPU per tick (min over repeats) of the tick path's functions, and the last metric.

Usage: python notes/h-tick/replaybench.py LOG.mcap [REPEATS]
Run it from the tree to measure (PYTHONSAFEPATH=1 PYTHONPATH=<tree>).
"""

import functools
import sys
import time
from pathlib import Path

from swarmd.recorder import LogFile

# (module, class or None, function)
TARGETS = [
    ("swarmd.core", "AgentCore", "_tick"),
    ("swarmd.core", "AgentCore", "_received"),
    ("swarmd.control_step", "ControlStep", "tick"),
    ("swarmd.control_step", "ControlStep", "swarm_statistics"),
    ("swarmd.control_step", "ControlStep", "_vehicle_command"),
    ("swarmd.local_planning", "LocalPlanning", "plan"),
    ("swarmd.local_planning", "PeerMotionBook", "peers"),
    ("agents.controller", "ErgodicController", "step"),
    ("agents.basis", None, "ergodic_metric"),
    ("protocol.models", "CkUpdate", "from_array"),
    ("protocol.models", "CkUpdate", "model_validate"),
    ("agents.intent", None, "intended_path"),
]
totals: dict[str, int] = {}
calls: dict[str, int] = {}
depth: dict[str, int] = {}


def wrap(name, fn):  # type: ignore[no-untyped-def]
    @functools.wraps(fn)
    def inner(*a, **k):  # type: ignore[no-untyped-def]
        if depth.get(name, 0):
            return fn(*a, **k)
        depth[name] = 1
        t0 = time.thread_time_ns()
        try:
            return fn(*a, **k)
        finally:
            totals[name] = totals.get(name, 0) + time.thread_time_ns() - t0
            calls[name] = calls.get(name, 0) + 1
            depth[name] = 0

    return inner


def install() -> None:
    import importlib

    for module, cls, func in TARGETS:
        mod = importlib.import_module(module)
        owner = getattr(mod, cls) if cls else mod
        name = f"{cls + '.' if cls else ''}{func}"
        original = owner.__dict__.get(func, getattr(owner, func)) if cls else getattr(owner, func)
        if isinstance(original, classmethod):
            setattr(owner, func, classmethod(wrap(name, original.__func__)))
        else:
            setattr(owner, func, wrap(name, original))
    # Module-level names imported elsewhere (from x import f) are not rebound: note it.


def run(path: Path) -> tuple[int, float, dict[str, int], dict[str, int]]:
    log = LogFile.open(path)
    inputs = [e.decode_input()[1] for e in log.entries() if e.is_input]
    core = log.build_core()
    totals.clear()
    calls.clear()
    for item in inputs:
        core.feed(item)
    ticks = calls.get("AgentCore._tick", 0)
    return ticks, core.last_metric, dict(totals), dict(calls)


def main() -> None:
    path = Path(sys.argv[1])
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    install()
    best: dict[str, float] = {}
    per_call: dict[str, float] = {}
    metric = 0.0
    ticks = 0
    for _ in range(repeats):
        ticks, metric, tot, cl = run(path)
        for name, ns in tot.items():
            us = ns / 1000.0 / max(ticks, 1)
            best[name] = min(best.get(name, us), us)
            per_call[name] = cl[name] / max(ticks, 1)
    print(f"ticks {ticks} last_metric {metric!r}")
    for name, us in sorted(best.items(), key=lambda kv: -kv[1]):
        print(f"{us:9.1f} us/tick  {per_call[name]:5.2f} calls/tick  {name}")


if __name__ == "__main__":
    main()
