# ruff: noqa  (a throw-away diagnostic of round 7)
# the oracle's own end-point E over starts moved by N(0, s^2) units: how much the yardstick swings
import sys, math, time
import numpy as np

sys.path.insert(0, "/work/wt-mav")
from tools.bench.ground_mavlink import rover_scenario
from tools.bench.coverage_metric import IndependentMetric, oracle_smc
from tools.sim.inprocess import resolve_agents

m = IndependentMetric()
seeds = [int(s) for s in sys.argv[1].split(",")]
jit = float(sys.argv[2])
n = int(sys.argv[3])
for seed in seeds:
    sc = rover_scenario(seed, 3, 120.0)
    base = np.array([a.start for a in resolve_agents(sc)])
    out = []
    for r in range(n):
        st = (
            base
            if r == 0
            else np.clip(
                base + jit * np.random.default_rng([seed, r]).standard_normal(base.shape),
                0.01,
                0.99,
            )
        )
        o = oracle_smc(m, "uniform", st, 120.0, 0.1, 1 / 25)
        out.append(m.error(o, "uniform"))
    out = np.array(out)
    print(
        seed,
        "E_oracle(120) first (scenario starts) %.5f" % out[0],
        "moved: min %.5f max %.5f max/min %.1f  gsd %.2f"
        % (
            out[1:].min(),
            out[1:].max(),
            out[1:].max() / out[1:].min(),
            math.exp(np.log(out[1:]).std()),
        ),
        flush=True,
    )
