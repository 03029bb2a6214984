# ruff: noqa: E501, E741, N816, SIM115  (a throw-away diagnostic of round 6)
import math
import pickle
import sys

import numpy as np

from agents.basis import CosineBasis

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 1
d = pickle.load(open(f"/tmp/hmav/diag{seed}.pkl", "rb"))
basis = CosineBasis(d["k"], d["lengths"])
dt = d["dt"]
ids = d["ids"]
truth = d["truth"]
T = len(truth[0])
L = basis.weights
phik = np.zeros(basis.shape)
phik[0, 0] = 1.0 / basis.norms[0, 0] * 1.0  # placeholder, replaced below
decay = math.exp(-dt / 300.0)
F = [basis.values(p) for p in truth]
I = np.zeros((T, *basis.shape))
W = np.zeros(T)
for t in range(1, T):
    I[t] = decay * I[t - 1] + sum(0.5 * dt * (f[t - 1] + f[t]) for f in F)
    W[t] = decay * W[t - 1] + 3 * dt
views = {a: {} for a in ids}
for a, state, own, ow, sw, swW, _n, _ctl, _plan in d["log"]:
    t = len(views[a])
    views[a][t] = (state[:2], sw, swW, own, ow)
# phik from a log row: uniform target in the agent's basis: phi_00 = 1/sqrt(area)... use the basis project
phik = basis.project(np.ones((100, 100)) / (d["lengths"][0] * d["lengths"][1]))


def err(c):
    return float(np.sum(L * (c - phik) ** 2))


def smc_dir(S, x):
    g = basis.weighted_gradient(L * S, x[None])[0]
    return -g / (np.linalg.norm(g) + 1e-30)


print("t  agent  E_view/E_true  dist(view,true)/E_true  lag_s  cos(view dir, true dir)")
for t in range(50, T, 100):
    ct = I[t] / W[t]
    for i, a in enumerate(ids):
        if t not in views[a]:
            continue
        x, sw, swW, own, ow = views[a][t]
        # lag: the s that minimizes the distance of the view to the truth at t - s
        best = min(
            range(0, 40),
            key=lambda s: np.sum(L * (sw - I[t - s] / W[t - s]) ** 2) if t - s > 0 else 1e9,
        )
        dv = np.sum(L * (sw - ct) ** 2)
        cv = float(smc_dir(sw - phik, truth[i][t]) @ smc_dir(ct - phik, truth[i][t]))
        print(
            f"{t * dt:5.1f} {a} {err(sw) / err(ct):6.3f} {dv / err(ct):8.4f} {best * dt:4.1f} {cv:6.3f} W {swW:6.1f}/{W[t]:6.1f}"
        )
