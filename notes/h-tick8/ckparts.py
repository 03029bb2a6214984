"""Per-step thread CPU of a c_k's receive (us per c_k, min over repeats)."""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log


def run(data):
    from agents.intent import dequantize_path
    from protocol import codec, keys
    from protocol.models import CkUpdate
    from swarmd.admission import admit
    from swarmd.inputs import Received

    clock = time.thread_time_ns
    core = data["log"].build_core()
    T = {}

    def add(k, v):
        T[k] = T.get(k, 0) + v

    n = 0
    for item in data["inputs"]:
        if type(item) is Received and item.key.endswith("/ck"):
            n += 1
            t0 = clock()
            core._already_held(item.key, item.payload)
            t1 = clock()
            keys.parse_key(item.key, core._admission.swarm)
            t2 = clock()
            codec.decode(item.payload, CkUpdate, bounds=core._admission.bounds)
            t3 = clock()
            admitted = admit(item, core._admission, item.now + core._wall_offset)
            t4 = clock()
            core._untimely(admitted, item.now)
            t5 = clock()
            message = admitted.message
            now = item.now
            coefficients = message.as_array()
            t6 = clock()
            reason = core.peers.accept_ck(
                message.agent, message.seq, message.time, message.weight, coefficients, now
            )
            t7 = clock()
            if reason is None:
                core.swarm_sum.advance(max(core._slot(now) - 1, core._tick_index - 1))
                t8 = clock()
                plan = None
                if message.plan:
                    path = dequantize_path(message.plan, core.basis.lengths)
                    t9 = clock()
                    if abs(message.plan_dt - core.settings.dt) <= 1e-6 * core.settings.dt:
                        plan = path
                    core.planning.motion.note_path(
                        message.agent, path, message.plan_dt, now, core._sent_age(message.time, now)
                    )
                    t10 = clock()
                else:
                    t9 = t10 = t8
                core._into_sum(message.agent, coefficients, message.weight, plan)
                t11 = clock()
                add("advance", t8 - t7)
                add("dequantize", t9 - t8)
                add("note_path", t10 - t9)
                add("sum.receive", t11 - t10)
            add("already_held", t1 - t0)
            add("parse_key", t2 - t1)
            add("decode", t3 - t2)
            add("admit(all)", t4 - t3)
            add("untimely", t5 - t4)
            add("as_array", t6 - t5)
            add("accept_ck", t7 - t6)
        else:
            core.feed(item)
    return {k: v / n / 1e3 for k, v in T.items()}, n


data = load_log(sys.argv[1])
best = {}
for _ in range(int(sys.argv[2]) if len(sys.argv) > 2 else 3):
    r, n = run(data)
    best = {k: min(best.get(k, 1e9), v) for k, v in r.items()}
print(n, "c_k;", " ".join(f"{k} {v:.1f}" for k, v in best.items()))
