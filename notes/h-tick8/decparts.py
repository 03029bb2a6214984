import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from replaybench import load_log

from protocol import codec
from protocol.models import FROM_FLOAT32, CkUpdate
from swarmd.inputs import Received

data = load_log(sys.argv[1])

clock = time.thread_time_ns
for _ in range(3):
    core = data["log"].build_core()
    T = {}
    n = {}
    for item in data["inputs"]:
        if type(item) is Received and (item.key.endswith("/ck") or "/sync" in item.key):
            kind = "ck" if item.key.endswith("/ck") else "state"
            t0 = clock()
            obj = codec._unpack(item.payload)
            t1 = clock()
            cls, body = codec._unpack_envelope(obj)
            t2 = clock()
            fields = codec._ck_fields(body) if cls is CkUpdate else body
            t3 = clock()
            msg = cls.__pydantic_validator__.validate_python(
                fields, context=FROM_FLOAT32 if cls is CkUpdate else None
            )
            t4 = clock()
            codec.decode(item.payload, cls, bounds=core._admission.bounds)
            t5 = clock()
            for k, a, b in (
                ("unpack", t0, t1),
                ("envelope", t1, t2),
                ("fields", t2, t3),
                ("validate", t3, t4),
                ("decode again", t4, t5),
            ):
                T[(kind, k)] = T.get((kind, k), 0) + b - a
            n[kind] = n.get(kind, 0) + 1
        core.feed(item)
    print(" ".join(f"{k[0]}.{k[1]} {v / n[k[0]] / 1e3:.1f}" for k, v in T.items()))
