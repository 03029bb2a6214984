"""Capture every SwarmSum call of a replay (pickled), or replay them: thread CPU of
receive+drop per receive (min of N) and a hash of the sum after every call (same bits?).

    python sumbench.py cap OUT.pkl LOGDIR     # with the base tree on PYTHONPATH
    python sumbench.py run OUT.pkl [REPEATS]  # base and branch, alternating
"""
import sys, pickle, time, hashlib
sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
import numpy as np
from agents.swarm_sum import SwarmSum
mode, path = sys.argv[1], sys.argv[2]
if mode == "cap":
    import replaybench as rb
    data = rb.load_log(sys.argv[3])
    calls = []
    orig_init = SwarmSum.__init__
    def init(self, basis, dt, memory, lookahead=32):
        calls.append(("init", (basis, dt, memory, lookahead)))
        orig_init(self, basis, dt, memory, lookahead)
    for name in ("receive", "drop", "advance", "ahead", "clear"):
        orig = getattr(SwarmSum, name)
        def wrap(self, *a, _o=orig, _n=name):
            calls.append((_n, tuple(np.array(x, copy=True) if isinstance(x, np.ndarray) else x for x in a)))
            return _o(self, *a)
        setattr(SwarmSum, name, wrap)
    SwarmSum.__init__ = init
    core = data["log"].build_core()
    for i in data["inputs"]: core.feed(i)
    pickle.dump(calls, open(path, "wb"))
    print(len(calls), "calls", sum(1 for c in calls if c[0] == "init"), "inits")
else:
    calls = pickle.load(open(path, "rb"))
    reps = int(sys.argv[3]) if len(sys.argv) > 3 else 7
    best = float("inf"); digest = None
    for _ in range(reps):
        h = hashlib.sha256(); s = None; spent = 0; n = 0
        tt = time.thread_time_ns
        for name, a in calls:
            if name == "init":
                from agents.basis import CosineBasis; b0 = a[0]; s = SwarmSum(CosineBasis(b0.k, b0.lengths), *a[1:]); continue
            t = tt()
            r = getattr(s, name)(*a)
            d = tt() - t
            if name in ("receive", "drop"): spent += d; n += name == "receive"
            if name == "ahead": h.update(r[0].tobytes()); h.update(np.float64(r[1]).tobytes())
            if name in ("receive", "advance"): h.update(s.integral.tobytes()); h.update(np.float64(s.weight).tobytes())
        best = min(best, spent / n / 1e3); digest = h.hexdigest()[:16]
    print(f"receive+drop {best:.1f} us per receive ({n}), state hash {digest}")
