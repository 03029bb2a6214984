# ruff: noqa
# Measurement script of notes/h-mem-round4.md (run with the venv python; see the note).
"""Categorise /proc/PID/smaps: python -m smaps PID [PID...] -> breakdown of RSS and USS (kB)."""

import collections
import os
import re
import sys


def mappings(pid):
    out = []
    cur = None
    with open(f"/proc/{pid}/smaps") as f:
        for line in f:
            m = re.match(r"^([0-9a-f]+)-([0-9a-f]+) (\S{4}) \S+ \S+ (\d+)\s*(.*)$", line)
            if m:
                cur = {
                    "start": int(m[1], 16),
                    "end": int(m[2], 16),
                    "perm": m[3],
                    "path": m[5].strip(),
                }
                out.append(cur)
                continue
            k, _, v = line.partition(":")
            if v.strip().endswith("kB"):
                cur[k] = int(v.split()[0])
    return out


def category(m, maps, i):
    p = m["path"]
    size = (m["end"] - m["start"]) // 1024
    if p:
        if p == "[heap]":
            return "heap (brk: main arena)"
        if p.startswith("["):
            return p
        base = os.path.basename(p)
        if "_zenoh" in base or "zenoh" in p.split("/site-packages/")[-1].split("/")[0]:
            return "lib zenoh"
        if "pydantic_core" in p:
            return "lib pydantic_core"
        if "numpy" in p or "openblas" in base or "gfortran" in base or "quadmath" in base:
            return "lib numpy+openblas"
        if "cryptography" in p or "libssl" in base or "libcrypto" in base:
            return "lib crypto/ssl"
        if "libpython" in base or re.match(r"python3(\.\d+)?$", base):
            return "lib python"
        if "msgpack" in p:
            return "lib msgpack"
        if "foxglove" in p:
            return "lib foxglove"
        if "zstandard" in p or "zstd" in base or "lz4" in base:
            return "lib zstd/lz4"
        if base.startswith("libc.so") or base.startswith("ld-linux") or base.startswith("libm.so"):
            return "lib libc/ld/libm"
        if p.endswith(".so") or ".so." in p or ".cpython-" in p:
            return "lib other"
        return "file other"
    # anonymous
    if m["perm"].startswith("rw"):
        prev = maps[i - 1] if i > 0 else None
        nxt = maps[i + 1] if i + 1 < len(maps) else None
        # glibc arena: rw part followed by ---p remainder summing to 64 MiB (aligned).
        if (
            nxt
            and nxt["perm"] == "---p"
            and not nxt["path"]
            and nxt["start"] == m["end"]
            and (nxt["end"] - m["start"]) == 64 << 20
            and m["start"] % (64 << 20) == 0
        ):
            return "malloc arena (thread)"
        if m["start"] % (64 << 20) == 0 and size == 65536:
            return "malloc arena (thread)"
        if (
            prev
            and prev["perm"] == "---p"
            and not prev["path"]
            and prev["end"] == m["start"]
            and (prev["end"] - prev["start"]) <= 64 * 1024
        ):
            if size in (2048, 2048 + 4) or 1990 <= size <= 2100:
                return "stack 2MiB (rust/tokio)"
            if 8000 <= size <= 8200:
                return "stack 8MiB (pthread/python)"
            return "stack other"
        return "anon other (obmalloc, numpy, mmap'd malloc)"
    return "anon noaccess"


def breakdown(pid):
    maps = mappings(pid)
    rss = collections.Counter()
    uss = collections.Counter()
    virt = collections.Counter()
    count = collections.Counter()
    for i, m in enumerate(maps):
        c = category(m, maps, i)
        rss[c] += m.get("Rss", 0)
        uss[c] += m.get("Private_Clean", 0) + m.get("Private_Dirty", 0)
        virt[c] += (m["end"] - m["start"]) // 1024
        count[c] += 1
    return {c: {"rss_kb": rss[c], "uss_kb": uss[c], "virt_kb": virt[c], "n": count[c]} for c in rss}


if __name__ == "__main__":
    tot = collections.defaultdict(lambda: collections.Counter())
    pids = sys.argv[1:]
    for pid in pids:
        for c, d in breakdown(pid).items():
            tot[c].update(d)
    n = len(pids)
    rows = sorted(tot.items(), key=lambda kv: -kv[1]["rss_kb"])
    print(
        f"{'category':45} {'RSS MB':>8} {'USS MB':>8} {'virt MB':>9} {'maps':>5}  (mean over {n})"
    )
    for c, d in rows:
        print(
            f"{c:45} {d['rss_kb'] / n / 1024:8.2f} {d['uss_kb'] / n / 1024:8.2f} {d['virt_kb'] / n / 1024:9.1f} {d['n'] / n:5.0f}"
        )
    print(
        f"{'TOTAL':45} {sum(d['rss_kb'] for d in tot.values()) / n / 1024:8.2f} {sum(d['uss_kb'] for d in tot.values()) / n / 1024:8.2f}"
    )
