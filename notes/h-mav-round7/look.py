# ruff: noqa  (a throw-away diagnostic of round 7)
# usage: look.py RUN_DIR [duration]
import sys, math
import numpy as np

sys.path.insert(0, "/work/wt-mav")
from tools.bench.ground_mavlink import _paths
from tools.bench.coverage_metric import IndependentMetric, oracle_smc

d = sys.argv[1]
dur = float(sys.argv[2]) if len(sys.argv) > 2 else 120.0
paths = _paths(__import__("pathlib").Path(d) / "trajectories.csv", 0.1)
L = min(len(p) for p in paths)
paths = [p[:L] for p in paths]
m = IndependentMetric()
starts = np.array([p[0] for p in paths])
orc = oracle_smc(m, "uniform", starts, dur, 0.1, 1 / 25)
print("rows", [len(p) for p in paths], "oracle", len(orc[0]))
for t in range(50, L + 1, 50):
    e = m.error([p[:t] for p in paths], "uniform")
    eo = m.error([o[:t] for o in orc], "uniform")
    sp = [
        np.linalg.norm(np.diff(p[t - 50 : t], axis=0), axis=1).sum() * 50 / 5 for p in paths
    ]  # m/s on 50 m field
    pos = [p[t - 1] for p in paths]
    dmin = min(np.linalg.norm(pos[i] - pos[j]) * 50 for i in range(3) for j in range(i + 1, 3))
    print(
        f"{t / 10:6.1f}s E {e:.5f} Eo {eo:.5f} r {e / eo:5.2f} speeds "
        + " ".join(f"{s:4.2f}" for s in sp)
        + " pos "
        + " ".join(f"({q[0]:.2f},{q[1]:.2f})" for q in pos)
        + f" dmin {dmin:5.1f}m"
    )
