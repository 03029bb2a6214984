# ruff: noqa  (a throw-away diagnostic of round 7)
# rescore run dirs: ticks, late, oracle_end_dip, own_end_dip, close_pairs (the bench's own functions)
import sys, json
from pathlib import Path

sys.path.insert(0, "/work/wt-mav")
from tools.bench.ground_mavlink import rover_scenario, score, diagnose
from tools.bench.coverage_metric import IndependentMetric

m = IndependentMetric()
for d in sys.argv[1:]:
    seed = int(Path(d).name.split("-s")[1].split("-")[0])
    sc = rover_scenario(seed, 3, 120.0)
    s = score(sc, Path(d) / "trajectories.csv", m)
    w = diagnose(sc, Path(d) / "trajectories.csv", m)
    print(d, seed, {k: round(v, 3) for k, v in {**s, **w}.items()}, flush=True)
