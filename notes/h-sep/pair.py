import math

import numpy as np

from agents.dynamics import Unicycle
from agents.local_planner import PeerMotion, PlannerLimits, World, plan_motion

L = PlannerLimits(
    speed=1.5, turn_rate=0.8, decel=1.2, radius=0.3, separation=1.0, margin=0.1, yield_margin=0.3
)
FIELD = (20.0, 20.0)
model = Unicycle(speed=1.5, turn_rate=0.8)


def run(starts, wants, seconds=6.0, path_every=6, phase=None, loss=0.0, rng=None):
    states = {a: np.array(s, float) for a, s in starts.items()}
    vel = {a: (1.5 * math.cos(s[2]), 1.5 * math.sin(s[2])) for a, s in states.items()}
    seen = {a: {b: (states[b][:2].copy(), vel[b], 0) for b in states} for a in states}
    shared = {a: None for a in states}
    phase = phase or {a: 0 for a in states}
    worst = math.inf
    for k in range(round(seconds / 0.1)):
        chosen = {}
        for a in sorted(states):
            u = np.array(wants[a])
            plan = np.array([model.step(states[a], u, 0.1 * (j + 1))[:2] for j in range(8)])
            peers = []
            for b in sorted(states):
                if b == a:
                    continue
                pos, v, at = seen[a][b]
                sh = shared[b]
                path, age = (None, 0.0) if sh is None else (sh[0], (k - sh[1]) * 0.1)
                peers.append(
                    PeerMotion(b, (float(pos[0]), float(pos[1])), v, (k - at) * 0.1, path, 0.1, age)
                )
            chosen[a] = plan_motion(
                a, states[a], vel[a], u, plan, World(FIELD, (), tuple(peers)), L
            )
        before = {a: states[a][:2].copy() for a in states}
        dict(vel)
        for a, local in chosen.items():
            states[a] = model.step(states[a], local.control, 0.1)
            v = float(local.control[0])
            vel[a] = (v * math.cos(states[a][2]), v * math.sin(states[a][2]))
            if (k + phase[a]) % path_every == 0:
                shared[a] = (np.vstack([before[a][None], local.path])[:12], k)
        for a in states:
            for b in states:
                if a != b and (rng is None or rng.random() >= loss):
                    seen[a][b] = (states[b][:2].copy(), vel[b], k + 1)
        P = [states[a][:2] for a in sorted(states)]
        worst = min(worst, float(np.linalg.norm(P[0] - P[1])))
    return worst


if __name__ == "__main__":
    print(
        run(
            {"r09": (0.7, 9.9, -1.57), "r11": (2.73, 4.38, 2.36)},
            {"r09": (1.5, 0.8), "r11": (1.5, -0.8)},
        )
    )
    for ph in range(6):
        print(
            ph,
            run(
                {"r09": (0.7, 9.9, -1.57), "r11": (2.73, 4.38, 2.36)},
                {"r09": (1.5, 0.8), "r11": (1.5, -0.8)},
                phase={"r09": ph, "r11": (ph * 7) % 6},
            ),
        )
