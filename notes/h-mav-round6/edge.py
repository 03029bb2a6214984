# ruff: noqa: E501  (a throw-away diagnostic of round 6)
"""What the edge strip costs: the oracle's E on the full square vs the same paths squeezed into
[d, 1 - d] (the strip the rovers cannot reach), and our run's share of samples near an edge."""

import sys

import numpy as np

from tools.bench import ground_mavlink as gm
from tools.bench.coverage_metric import IndependentMetric, oracle_smc

m = IndependentMetric()
d = float(sys.argv[1]) if len(sys.argv) > 1 else 0.014
rows = []
for seed in range(8):
    sc = gm.rover_scenario(seed, 3, 120.0)
    paths = gm._paths(
        __import__("pathlib").Path(f"/tmp/hmav/base/replica-s{seed}/trajectories.csv"), sc.dt
    )
    starts = np.array([p[0] for p in paths])
    orc = oracle_smc(m, "uniform", starts, 120.0, sc.dt, sc.swarm.dynamics.speed)
    sq = [d + (1 - 2 * d) * o for o in orc]
    e_o, e_sq, e_us = m.error(orc, "uniform"), m.error(sq, "uniform"), m.error(paths, "uniform")
    near = np.mean(np.concatenate([np.min(np.minimum(p, 1 - p), axis=1) < 0.02 for p in paths]))
    onear = np.mean(np.concatenate([np.min(np.minimum(p, 1 - p), axis=1) < 0.02 for p in orc]))
    rows.append((e_us / e_o, e_us / e_sq))
    print(
        f"seed {seed}: E_oracle {e_o:.5f} squeezed {e_sq:.5f} (+{e_sq - e_o:.5f}); ours {e_us:.5f}; ratio {e_us / e_o:.2f} -> {e_us / e_sq:.2f}; within 1 m of an edge: ours {near:.3f} oracle {onear:.3f}"
    )
r = np.array(rows)
print("geometric means:", np.exp(np.log(r).mean(axis=0)))
