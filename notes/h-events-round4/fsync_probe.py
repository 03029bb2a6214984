# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""fsync / fdatasync of 300-byte appends on this disk (what the store pays per batch)."""

import os
import tempfile
import time

d = tempfile.mkdtemp(dir="/tmp")
p = os.path.join(d, "j.log")
fd = os.open(p, os.O_WRONLY | os.O_CREAT, 0o644)
for name, fn in (("fsync", os.fsync), ("fdatasync", os.fdatasync)):
    ts = []
    for i in range(200):
        os.write(fd, b"x" * 300)
        t = time.perf_counter()
        fn(fd)
        ts.append((time.perf_counter() - t) * 1e3)
    ts.sort()
    print(name, "p50 %.3f p90 %.3f p99 %.3f max %.3f ms" % (ts[100], ts[180], ts[198], ts[-1]))
ts = []
for i in range(200):
    t = time.perf_counter()
    f = os.open(p, os.O_WRONLY)
    os.lseek(f, 0, 2)
    os.write(f, b"y" * 300)
    os.fsync(f)
    os.close(f)
    ts.append((time.perf_counter() - t) * 1e3)
ts.sort()
print("open+write+fsync+close p50 %.3f p99 %.3f" % (ts[100], ts[198]))
