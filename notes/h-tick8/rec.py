"""Replay a recording's inputs through a fresh core and record them anew into OUT."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

from swarmd.recorder import McapRecorder

data = load_log(sys.argv[1])
core = data["log"].build_core()
seg = float(sys.argv[3]) if len(sys.argv) > 3 else 1e9
rec = McapRecorder(
    Path(sys.argv[2]), core, segment_s=seg, keep=1000, flush_interval=0.0 if seg < 1e9 else 1.0
)
for item in data["inputs"]:
    rec.record_input(item)
    rec.record_result(item, core.feed(item))
rec.close()
assert rec.failed is None
print(
    "recorded", len(data["inputs"]), "inputs to", sys.argv[2], [p.name for p in rec.files_written]
)
