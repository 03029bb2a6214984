# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""What one group commit costs when 8 processes sync the same event at the same moment
(as 8 daemons do), three ways, interleaved round by round so all see the same load:
  append+fsync:       the store's way (the size grows: a journal commit of the inode);
  prealloc+fdatasync: overwrite blocks already written with zeros, then fdatasync (no
                      metadata to commit when the size and the extents do not change);
  fallocate+fdatasync: blocks reserved with fallocate (unwritten extents), write, fdatasync.
Prints per-op and per-round max (the slowest of the 8, the bench's all-daemon figure).
usage: fsync_fleet_probe.py [procs] [rounds] [dir]"""

import multiprocessing as mp
import os
import sys
import tempfile
import time

MODES = ("append+fsync", "prealloc+fdatasync", "fallocate+fdatasync")


def worker(i, d, rounds, barrier, out):
    rec = b"x" * 300
    paths = {m: os.path.join(d, f"{i}-{k}.log") for k, m in enumerate(MODES)}
    fd = os.open(paths["prealloc+fdatasync"], os.O_WRONLY | os.O_CREAT, 0o644)
    os.write(fd, b"\0" * (1 << 20))
    os.fsync(fd)
    os.close(fd)
    fd = os.open(paths["fallocate+fdatasync"], os.O_WRONLY | os.O_CREAT, 0o644)
    os.posix_fallocate(fd, 0, 1 << 20)
    os.fsync(fd)
    os.close(fd)
    offs = dict.fromkeys(MODES, 0)
    res = []
    for r in range(rounds):
        mode = MODES[r % len(MODES)]
        barrier.wait()
        t = time.perf_counter()
        fd = os.open(paths[mode], os.O_WRONLY | os.O_CREAT, 0o644)
        os.lseek(fd, offs[mode], 0)
        os.write(fd, rec)
        (os.fsync if mode == "append+fsync" else os.fdatasync)(fd)
        os.close(fd)
        res.append((r, mode, (time.perf_counter() - t) * 1e3))
        offs[mode] += len(rec)
        time.sleep(0.02)
    out.put(res)


def q(ts, p):
    ts = sorted(ts)
    return ts[min(len(ts) - 1, int(p * len(ts)))]


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 300
    d = tempfile.mkdtemp(dir=sys.argv[3] if len(sys.argv) > 3 else "/tmp")
    print("load start", open("/proc/loadavg").read().strip())
    barrier, out = mp.Barrier(n), mp.Queue()
    ps = [mp.Process(target=worker, args=(i, d, rounds, barrier, out)) for i in range(n)]
    for p in ps:
        p.start()
    allres = [out.get() for _ in ps]
    for p in ps:
        p.join()
    for mode in MODES:
        ops = [ms for res in allres for (r, m, ms) in res if m == mode]
        per_round = {}
        for res in allres:
            for r, m, ms in res:
                if m == mode:
                    per_round[r] = max(per_round.get(r, 0.0), ms)
        mx = list(per_round.values())
        print(
            f"{mode:22s} per op n {len(ops)} p50/p90/p99 {q(ops, 0.5):.2f}/{q(ops, 0.9):.2f}/{q(ops, 0.99):.2f}"
            f" | slowest of {n} per round n {len(mx)} p50/p90/p99 {q(mx, 0.5):.2f}/{q(mx, 0.9):.2f}/{q(mx, 0.99):.2f} ms"
        )
    print("load end", open("/proc/loadavg").read().strip())
