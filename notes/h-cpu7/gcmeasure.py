import gc
import sys
import time

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parents[1] / "h-rx"))
import replaycost
from replaybench import load_log

d = load_log(sys.argv[1])
if len(sys.argv) > 2 and sys.argv[2] == "freeze":
    gc.freeze()
stats = {0: [0, 0], 1: [0, 0], 2: [0, 0]}
t = [0]


def cb(phase, info):
    if phase == "start":
        t[0] = time.thread_time_ns()
    else:
        s = stats[info["generation"]]
        s[0] += 1
        s[1] += time.thread_time_ns() - t[0]


gc.callbacks.append(cb)
print("objects tracked", len(gc.get_objects()), "frozen", gc.get_freeze_count())
t0 = time.thread_time_ns()
res = replaycost.once(d)
el = time.thread_time_ns() - t0
ticks = sum(1 for i in d["inputs"] if type(i).__name__ == "Tick")
print("ticks", ticks, "replay us/tick", el / ticks / 1e3)
for g, (n, ns) in stats.items():
    print(
        f"gen{g}: {n / ticks:.3f} per tick, {ns / max(n, 1) / 1e3:.0f} us each,"
        f" {ns / ticks / 1e3:.1f} us/tick"
    )
