"""Bit check: replay a recording through a fresh core and a McapRecorder (fixed clock);
hash every effect list (repr), every Publish's encoded bytes, the final metric and every
message the recorder wrote (but timing records). Run in each tree, compare the output."""

import hashlib
import itertools
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log


def main():
    from protocol import codec
    from swarmd.effects import Publish
    from swarmd.recorder import McapRecorder, group_runs
    from swarmd.recorder.format import TOPIC_TIMING

    data = load_log(sys.argv[1])
    core = data["log"].build_core()
    eff = hashlib.sha256()
    pub = hashlib.sha256()
    out = hashlib.sha256()
    counter = itertools.count(1_700_000_000_000_000_000, 1000)
    n_pub = 0
    with tempfile.TemporaryDirectory() as folder:
        rec = McapRecorder(
            Path(folder), core, segment_s=1e9, keep=1000, clock=lambda: next(counter)
        )
        for item in data["inputs"]:
            rec.record_input(item)
            effects = core.feed(item)
            rec.record_result(item, effects)
            eff.update(repr(effects).encode())
            for e in effects:
                if type(e) is Publish:
                    pub.update(e.key.encode())
                    pub.update(codec.encode(e.message))
                    n_pub += 1
        rec.close()
        assert rec.failed is None, rec.failed
        n = 0
        for run in group_runs([Path(folder)]):
            for seg in run:
                for entry in seg.entries():
                    if entry.topic == TOPIC_TIMING:
                        continue
                    out.update(f"{entry.topic}|{entry.log_time}|{entry.sequence}|".encode())
                    out.update(entry.data)
                    n += 1
    print("inputs", len(data["inputs"]), "publishes", n_pub, "records", n)
    print("effects", eff.hexdigest()[:16])
    print("publish", pub.hexdigest()[:16])
    print("records", out.hexdigest()[:16])
    print("last_metric", repr(core.last_metric))


main()
