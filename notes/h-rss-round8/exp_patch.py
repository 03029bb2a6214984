# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# patch a tree copy (argv[1]) so that swarmd.cli.run, with EXP_STATS="t1,t2,..", writes mallinfo2 of
# its process at those seconds to /tmp/hrss/mi/<pid>.jsonl; EXP_NOTRIM=1 skips trim_heap; EXP_TRIM_AT.
import sys

p = sys.argv[1] + "/swarmd/cli.py"
s = open(p).read()
hook = """    if os.environ.get("EXP_STATS"):
        import threading
        def _stats() -> None:
            import ctypes, json, time
            class MI(ctypes.Structure):
                _fields_ = [(k, ctypes.c_size_t) for k in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]
            libc = ctypes.CDLL(None); libc.mallinfo2.restype = MI
            t0 = time.monotonic()
            for t in [float(x) for x in os.environ["EXP_STATS"].split(",")]:
                time.sleep(max(0.0, t0 + t - time.monotonic()))
                m = libc.mallinfo2()
                rss = [l for l in open("/proc/self/smaps_rollup") if l.startswith("Rss")][0].split()[1]
                with open(f"/tmp/hrss/mi/{os.getpid()}.jsonl", "a") as f:
                    f.write(json.dumps({"t": t, "rss": int(rss) / 1024, "arena": m.arena / 2**20, "used": m.uordblks / 2**20, "free": m.fordblks / 2**20, "top": m.keepcost / 2**20, "mmapped": m.hblkhd / 2**20}) + "\\n")
        threading.Thread(target=_stats, daemon=True).start()
"""
if "trim_heap()  #" in s:
    s = s.replace(
        """    trim_heap()  # the start's garbage (swarmd.zenoh_runtime): all imports are done by now
""",
        """    if os.environ.get("EXP_TRIM_AT"):
        import threading
        threading.Timer(float(os.environ["EXP_TRIM_AT"]), trim_heap).start()
    elif not os.environ.get("EXP_NOTRIM"):
        trim_heap()
"""
        + hook,
    )
else:
    s = s.replace(
        """    daemon.install_signal_handlers()
    import zenoh
""",
        """    daemon.install_signal_handlers()
    import zenoh
"""
        + hook,
    )
open(p, "w").write(s)
