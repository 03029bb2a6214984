"""Every `SwarmSum` call of a replay, captured and played again: thread CPU of receive + drop
per receive (the minimum over REPEATS) and a hash of the sum after every call, so two trees
can be compared for speed and for the same bits.

    cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=<base> python <copy>/sumbench.py cap OUT.pkl LOGDIR
    cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=<tree> python <copy>/sumbench.py run OUT.pkl [REPEATS]
"""

from __future__ import annotations

import hashlib
import pickle
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from agents.basis import CosineBasis
from agents.swarm_sum import SwarmSum

Call = tuple[str, tuple[Any, ...]]


def capture(out: str, folder: str) -> None:
    from replaybench import load_log

    data = load_log(folder)
    calls: list[Call] = []
    original_init = SwarmSum.__init__

    def init(
        self: SwarmSum, basis: CosineBasis, dt: float, memory: Any, lookahead: int = 32
    ) -> None:
        calls.append(("init", (basis.k, basis.lengths, dt, memory, lookahead)))
        original_init(self, basis, dt, memory, lookahead)

    def wrapped(name: str) -> Any:
        original = getattr(SwarmSum, name)

        def call(self: SwarmSum, *args: Any) -> Any:
            copies = tuple(np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args)
            calls.append((name, copies))
            return original(self, *args)

        return call

    for name in ("receive", "drop", "advance", "ahead", "clear"):
        setattr(SwarmSum, name, wrapped(name))
    SwarmSum.__init__ = init  # type: ignore[method-assign]
    core = data["log"].build_core()
    for item in data["inputs"]:
        core.feed(item)
    with open(out, "wb") as f:
        pickle.dump(calls, f)
    print(len(calls), "calls")


def play(calls: list[Call]) -> tuple[float, str]:
    digest = hashlib.sha256()
    total = SwarmSum(CosineBasis(), 0.1, None)
    spent = receives = 0
    clock = time.thread_time_ns
    for name, args in calls:
        if name == "init":
            k, lengths, dt, memory, lookahead = args
            total = SwarmSum(CosineBasis(k, lengths), dt, memory, lookahead)
            continue
        start = clock()
        result = getattr(total, name)(*args)
        took = clock() - start
        if name in ("receive", "drop"):
            spent += took
            receives += name == "receive"
        if name == "ahead":
            digest.update(result[0].tobytes() + np.float64(result[1]).tobytes())
        if name in ("receive", "advance"):
            digest.update(total.integral.tobytes() + np.float64(total.weight).tobytes())
    return spent / max(receives, 1) / 1e3, digest.hexdigest()[:16]


def main() -> None:
    if sys.argv[1] == "cap":
        capture(sys.argv[2], sys.argv[3])
        return
    with open(sys.argv[2], "rb") as f:
        calls = pickle.load(f)
    repeats = int(sys.argv[3]) if len(sys.argv) > 3 else 7
    results = [play(calls) for _ in range(repeats)]
    count = sum(1 for name, _ in calls if name == "receive")
    print(f"receive+drop {min(r[0] for r in results):.1f} us per receive ({count}), state hash")
    print(f"  {results[-1][1]}")


if __name__ == "__main__":
    main()
