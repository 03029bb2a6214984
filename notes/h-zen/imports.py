# ruff: noqa
# Measurement script of notes/h-zen.md (copied from notes/h-mem-round4/) (run with the venv python; see the note).
import importlib
import sys


def mem():
    r = {}
    with open("/proc/self/smaps_rollup") as f:
        for line in f:
            k, _, v = line.partition(":")
            if v.strip().endswith("kB"):
                r[k] = int(v.split()[0])
    return r["Rss"] / 1024, (r["Private_Clean"] + r["Private_Dirty"]) / 1024, r["Anonymous"] / 1024


if __name__ == "__main__":
    prev = mem()
    print(
        f"{'start':40} RSS {prev[0]:6.1f} USS {prev[1]:6.1f} anon {prev[2]:6.1f}  mods {len(sys.modules)}"
    )
    for name in sys.argv[1:]:
        n0 = len(sys.modules)
        importlib.import_module(name)
        cur = mem()
        print(
            f"{name:40} RSS {cur[0]:6.1f} (+{cur[0] - prev[0]:5.1f}) USS {cur[1]:6.1f} (+{cur[1] - prev[1]:5.1f}) anon +{cur[2] - prev[2]:5.1f}  mods +{len(sys.modules) - n0}"
        )
        prev = cur
