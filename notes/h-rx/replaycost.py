"""Uninstrumented replay: thread CPU per tick of the recorder (record_input + record_result),
of the core on received inputs, of the core on ticks; min over repeats."""
import sys, time, tempfile, shutil
from pathlib import Path
sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent)); import replaybench as rb
from protocol import codec
from swarmd.effects import Publish
from swarmd.inputs import Tick, Received
from swarmd.recorder import McapRecorder
data = rb.load_log(sys.argv[1])
inputs = data["inputs"]
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 5
tt = time.thread_time_ns
best = None
for _ in range(reps):
    core = data["log"].build_core()
    d = tempfile.mkdtemp(prefix="rb2-")
    rec = McapRecorder(Path(d), core, segment_s=1e9, keep=1000)
    acc = {"rec": 0, "recv": 0, "tick": 0, "other": 0, "pub": 0}
    ticks = 0
    for item in inputs:
        t0 = tt(); rec.record_input(item); t1 = tt()
        eff = core.feed(item); t2 = tt()
        rec.record_result(item, eff); t3 = tt()
        for e in eff:
            if type(e) is Publish: codec.encode(e.message)
        t4 = tt()
        acc["rec"] += (t1 - t0) + (t3 - t2)
        acc["pub"] += t4 - t3
        k = type(item)
        if k is Tick: acc["tick"] += t2 - t1; ticks += 1
        elif k is Received:
            acc["recv"] += t2 - t1
            kind = "ck" if item.key.endswith("/ck") else "state" if "/near/" in item.key else "q"
            acc["recv_" + kind] = acc.get("recv_" + kind, 0) + t2 - t1
            acc["n_" + kind] = acc.get("n_" + kind, 0) + 1
        else: acc["other"] += t2 - t1
    t0 = tt(); rec.close(); acc["rec"] += tt() - t0
    assert rec.failed is None, rec.failed
    shutil.rmtree(d)
    if best is None: best = dict(acc)
    else: best = {k: min(best.get(k, v), v) for k, v in acc.items()}
print(f"{Path(sys.modules['swarmd'].__file__).parent.parent}: us/tick (min of {reps}) " + " ".join(f"{k} {v/ticks/1e3:.0f}" for k, v in best.items() if not k.startswith("n_")) + " per message: " + " ".join(f"{k} {best['recv_' + k] / best['n_' + k] / 1e3:.1f}" for k in ("ck", "state", "q")) + f" last_metric {core.last_metric!r}")
