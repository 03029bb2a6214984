# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""What one group commit of ~300 bytes costs on this disk, two ways, interleaved so both see
the same load: an append + fsync (the size changes: a journal commit of the inode) against
an overwrite of blocks already written (preallocated with zeros) + fdatasync (data only)."""

import os
import sys
import tempfile
import time

n = int(sys.argv[1]) if len(sys.argv) > 1 else 300
d = tempfile.mkdtemp(dir="/tmp")
append = os.path.join(d, "append.log")
pre = os.path.join(d, "pre.log")
with open(pre, "wb") as f:
    f.write(b"\0" * (1 << 20))
    f.flush()
    os.fsync(f.fileno())
ta, tp = [], []
size_a = size_p = 0
rec = b"x" * 300
for i in range(n):
    t = time.perf_counter()
    fd = os.open(append, os.O_WRONLY | os.O_CREAT, 0o644)
    os.lseek(fd, size_a, 0)
    os.write(fd, rec)
    os.fsync(fd)
    os.close(fd)
    ta.append((time.perf_counter() - t) * 1e3)
    size_a += len(rec)
    t = time.perf_counter()
    fd = os.open(pre, os.O_WRONLY)
    os.lseek(fd, size_p, 0)
    os.write(fd, rec)
    os.fdatasync(fd)
    os.close(fd)
    tp.append((time.perf_counter() - t) * 1e3)
    size_p += len(rec)
    time.sleep(0.01)
for name, ts in (("append+fsync", ta), ("prealloc overwrite+fdatasync", tp)):
    ts.sort()
    q = lambda p: ts[min(len(ts) - 1, int(p * len(ts)))]
    print(
        f"{name}: n {len(ts)} p50 {q(0.5):.3f} p90 {q(0.9):.3f} p99 {q(0.99):.3f} max {ts[-1]:.3f} ms"
    )
print("load", open("/proc/loadavg").read().strip())
