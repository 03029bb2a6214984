"""The replay of `replaybench.py` without wrappers: thread CPU per tick of the recorder
(`record_input` + `record_result` + close), of the core on received inputs (by kind: c_k,
state, other) and on ticks, and of encoding what is published; the minimum over REPEATS.

    cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=<tree> python <copy>/replaycost.py LOGDIR [REPEATS]
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

from replaybench import load_log


def kind_of(key: str) -> str:
    if key.endswith("/ck"):
        return "ck"
    return "state" if "/near/" in key or key.endswith("/state") else "other"


def once(data: dict[str, Any]) -> tuple[dict[str, int], int, float]:
    from protocol import codec
    from swarmd.effects import Publish
    from swarmd.inputs import Received, Tick
    from swarmd.recorder import McapRecorder

    clock = time.thread_time_ns
    core = data["log"].build_core()
    folder = tempfile.mkdtemp(prefix="replaycost-")
    recorder = McapRecorder(Path(folder), core, segment_s=1e9, keep=1000)
    spent: dict[str, int] = {"recorder": 0, "received": 0, "tick": 0, "publish": 0}
    ticks = 0
    for item in data["inputs"]:
        t0 = clock()
        recorder.record_input(item)
        t1 = clock()
        effects = core.feed(item)
        t2 = clock()
        recorder.record_result(item, effects)
        t3 = clock()
        for effect in effects:
            if type(effect) is Publish:
                codec.encode(effect.message)
        t4 = clock()
        spent["recorder"] += (t1 - t0) + (t3 - t2)
        spent["publish"] += t4 - t3
        if type(item) is Tick:
            spent["tick"] += t2 - t1
            ticks += 1
        elif type(item) is Received:
            spent["received"] += t2 - t1
            kind = kind_of(item.key)
            spent["received_" + kind] = spent.get("received_" + kind, 0) + t2 - t1
            spent["count_" + kind] = spent.get("count_" + kind, 0) + 1
    t0 = clock()
    recorder.close()
    spent["recorder"] += clock() - t0
    assert recorder.failed is None, recorder.failed
    shutil.rmtree(folder)
    return spent, ticks, core.last_metric


def main() -> None:
    data = load_log(sys.argv[1])
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    best: dict[str, int] = {}
    ticks, metric = 0, 0.0
    for _ in range(repeats):
        spent, ticks, metric = once(data)
        best = {k: min(best.get(k, v), v) for k, v in spent.items()}
    totals = " ".join(
        f"{k} {v / ticks / 1e3:.0f}" for k, v in best.items() if not k.startswith("count_")
    )
    each = " ".join(
        f"{kind} {best['received_' + kind] / best['count_' + kind] / 1e3:.1f}"
        for kind in ("ck", "state", "other")
        if best.get("count_" + kind)
    )
    tree = Path(sys.modules["swarmd"].__file__ or "").parent.parent
    print(f"{tree}: us/tick (min of {repeats}) {totals}; us per message: {each}; last_metric")
    print(f"  {metric!r}")


if __name__ == "__main__":
    main()
