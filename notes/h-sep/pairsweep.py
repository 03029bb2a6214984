import math
import sys

import numpy as np

sys.path.insert(0, "notes/h-sep")
from pair import run

rng = np.random.default_rng(int(sys.argv[1]))
worst = []
for i in range(int(sys.argv[2])):
    a = np.array([10.0, 10.0])
    ha = rng.uniform(-math.pi, math.pi)
    D = rng.uniform(3.5, 7.0)
    beta = ha + rng.uniform(-1.2, 1.2)
    b = a + D * np.array([math.cos(beta), math.sin(beta)])
    hb = beta + math.pi + rng.uniform(-1.0, 1.0)
    wa = (1.5, float(rng.choice([-0.8, -0.4, 0.0, 0.4, 0.8])))
    wb = (1.5, float(rng.choice([-0.8, -0.4, 0.0, 0.4, 0.8])))
    ph = {"r01": int(rng.integers(0, 6)), "r02": int(rng.integers(0, 6))}
    g = run({"r01": (*a, ha), "r02": (*b, hb)}, {"r01": wa, "r02": wb}, seconds=6.0, phase=ph)
    worst.append((g, i))
    if g < 1.0:
        print("BREACH", i, g, a.tolist(), ha, b.tolist(), hb, wa, wb, ph, flush=True)
print(sorted(worst)[:5])
