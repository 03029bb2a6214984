# ruff: noqa: E402, E501, SIM115  (a throw-away diagnostic of round 6)
import pickle
import sys

import numpy as np

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 1
d = pickle.load(open(f"/tmp/hmav/diag{seed}.pkl", "rb"))
tr = list(d["truth"])
from tools.bench.coverage_metric import IndependentMetric, oracle_smc

m = IndependentMetric()
starts = np.array([p[0] for p in tr])
orc = oracle_smc(m, "uniform", starts, 120.0, 0.1, 0.04)
for t in range(0, 600, 25):
    p = [x[t] for x in tr]
    o = [x[t] for x in orc]

    def dd(a, b):
        return np.linalg.norm(a - b) * 50

    print(
        f"{t / 10:5.1f} ours "
        + " ".join(f"({q[0]:.2f},{q[1]:.2f})" for q in p)
        + f" d12 {dd(p[0], p[1]):5.1f} d13 {dd(p[0], p[2]):5.1f} d23 {dd(p[1], p[2]):5.1f} | oracle "
        + " ".join(f"({q[0]:.2f},{q[1]:.2f})" for q in o)
        + f" min d {min(dd(o[0], o[1]), dd(o[0], o[2]), dd(o[1], o[2])):5.1f}"
    )
