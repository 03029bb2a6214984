"""Thread CPU of the recorder's tick path pieces during the replay (us per tick, min of 3)."""

import functools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

T = {}
clock = time.thread_time_ns


def wrap(owner, name, label):
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def timed(*a, **k):
        t0 = clock()
        try:
            return fn(*a, **k)
        finally:
            T[label] = T.get(label, 0) + clock() - t0

    setattr(owner, name, timed)
    return timed


def install():
    import swarmd.recorder.encoder as enc
    from swarmd.recorder import encoder, inputs, messages, writer

    t = wrap(inputs, "encode_input", "encode_input")
    enc.encode_input = t
    t = wrap(inputs, "encode_result", "encode_result")
    enc.encode_result = t
    t = wrap(inputs, "tick_facts", "tick_facts")
    enc.tick_facts = t
    wrap(encoder.RecordEncoder, "write", "write(timing/phi)")
    wrap(writer.McapRecorder, "_write_batch", "_write_batch")
    wrap(messages.ChunkAppender, "add", "ChunkAppender.add")
    wrap(writer.McapRecorder, "after_result", "after_result")
    wrap(writer.McapRecorder, "emit_received", "emit_received")


def run(data):
    import tempfile
    from pathlib import Path

    from swarmd.inputs import Tick
    from swarmd.recorder import McapRecorder

    core = data["log"].build_core()
    T.clear()
    ticks = 0
    with tempfile.TemporaryDirectory() as folder:
        rec = McapRecorder(Path(folder), core, segment_s=1e9, keep=1000)
        for item in data["inputs"]:
            t0 = clock()
            rec.record_input(item)
            T["record_input"] = T.get("record_input", 0) + clock() - t0
            effects = core.feed(item)
            t0 = clock()
            rec.record_result(item, effects)
            k = "record_result[Tick]" if type(item) is Tick else "record_result[other]"
            T[k] = T.get(k, 0) + clock() - t0
            ticks += type(item) is Tick
        rec.close()
    return {k: v / ticks / 1e3 for k, v in T.items()}


install()
data = load_log(sys.argv[1])
best = {}
for _ in range(3):
    r = run(data)
    best = {k: min(best.get(k, 1e9), v) for k, v in r.items()}
print(" ".join(f"{k} {v:.1f}" for k, v in sorted(best.items(), key=lambda kv: -kv[1])))
