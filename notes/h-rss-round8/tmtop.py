# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# python -OO tmtop.py [FILTER]: tracemalloc over the daemon's imports (swarmd.cli, config, daemon,
# recorder); total traced, and the top tracebacks whose frames mention FILTER.
import tracemalloc, sys
from swarmd.startup_env import prepare_process

prepare_process()
tracemalloc.start(60)
import swarmd.config, swarmd.daemon, swarmd.cli, swarmd.recorder

snap = tracemalloc.take_snapshot()
tot = sum(t.size for t in snap.traces)
print(
    f"traced after imports {tot / 1e6:.3f} MB, {len(snap.traces)} blocks, modules {len(sys.modules)}"
)
if len(sys.argv) > 1:
    f = sys.argv[1]
    stats = snap.filter_traces([tracemalloc.Filter(True, f"*{f}*", all_frames=True)]).statistics(
        "traceback"
    )
    print(f"matching {f}: {sum(s.size for s in stats) / 1e6:.3f} MB")
    for s in stats[:3]:
        print(f"--- {s.size / 1e3:.1f} kB x{s.count}")
        for line in s.traceback.format()[-24:]:
            print(line)
