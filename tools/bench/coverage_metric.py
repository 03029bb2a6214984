"""An independent yardstick for coverage: its own basis, targets and the centralized oracle.

Written apart from `agents` on purpose (nothing from `agents` is imported), so that a
mistake in our basis, target or statistics cannot flatter our controller:

- the basis: F_k(x) = prod_i cos(k_i pi x_i) / h_k on [0, 1]^2, h_k the L2 norm, k_i < K;
- the weights Lambda_k = (1 + |k|^2)^-1.5;
- the target's phi_k by a 200 x 200 Gauss-Legendre rule of the density, normalized to
  integrate to 1 by the same rule;
- a trajectory's c_k as the trapezoid time average of F_k over its samples, pooled over the
  agents (each agent's time counts alike), from t = 0;
- E = sum_k Lambda_k (c_k - phi_k)^2.

The oracle is centralized SMC (Mathew & Mezic 2011): each tick every agent sees the pooled
samples of every agent up to now, and moves at full speed along u = -u_max B / |B| with
B = sum_k Lambda_k S_k grad F_k(x), S_k = t_total (c_k - phi_k); a step that would leave
the square is reflected at the wall (the cosines are mirror-symmetric there). With `stalls`,
an agent whose controller stalls holds its last velocity (mirrored at the walls) for the
stall, as a starved robot does: the oracle's cost of the same lost ticks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = [
    "TARGET_DENSITIES",
    "IndependentMetric",
    "oracle_smc",
    "reflect",
]

K_DEFAULT = 10
QUADRATURE = 200


def _gaussian(x: Array, y: Array, centre: tuple[float, float], variance: float) -> Array:
    return np.asarray(np.exp(-0.5 * ((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / variance))


def _uniform(x: Array, y: Array) -> Array:
    return np.ones_like(x)


def _bimodal(x: Array, y: Array) -> Array:
    """Two equal Gaussian bumps at (0.3, 0.3) and (0.7, 0.7), variance 0.01 per axis."""
    return _gaussian(x, y, (0.3, 0.3), 0.01) + _gaussian(x, y, (0.7, 0.7), 0.01)


def _ee_dd(x: Array, y: Array, weights: Array) -> Array:
    """Mean of a normalized attraction at (0.7, 0.3) and a normalized avoidance 1 - G at
    (0.3, 0.7), variance 0.01 per axis (each part integrates to 1 before the mean)."""
    ee = _gaussian(x, y, (0.7, 0.3), 0.01)
    dd = 1.0 - _gaussian(x, y, (0.3, 0.7), 0.01)
    return 0.5 * ee / float(np.sum(weights * ee)) + 0.5 * dd / float(np.sum(weights * dd))


TARGET_DENSITIES: dict[str, str] = {
    "uniform": "1",
    "bimodal": "G(0.3, 0.3) + G(0.7, 0.7), variance 0.01",
    "ee-dd": "(G(0.7, 0.3) / |G| + (1 - G(0.3, 0.7)) / |1 - G|) / 2, variance 0.01",
}


class IndependentMetric:
    """phi_k of the benchmark targets and E of sampled trajectories, on [0, 1]^2."""

    def __init__(self, k: int = K_DEFAULT, quadrature: int = QUADRATURE) -> None:
        if k < 1 or quadrature < 2:
            raise ValueError(f"k must be >= 1 and quadrature >= 2, got {k}, {quadrature}")
        self.k = k
        ks = np.arange(k, dtype=np.float64)
        self.wave = ks * math.pi
        axis_norm = np.where(ks == 0, 1.0, math.sqrt(0.5))
        self.h = np.outer(axis_norm, axis_norm)  # (K, K)
        self.lam = (1.0 + ks[:, None] ** 2 + ks[None, :] ** 2) ** -1.5
        nodes, weights = np.polynomial.legendre.leggauss(quadrature)
        self.nodes = 0.5 * (nodes + 1.0)
        self.node_weights = 0.5 * weights
        self._phik: dict[str, Array] = {}

    def phik(self, target: str) -> Array:
        """The target's phi_k (K, K) by Gauss-Legendre quadrature. Raises ValueError."""
        if target in self._phik:
            return self._phik[target]
        x, y = np.meshgrid(self.nodes, self.nodes, indexing="ij")
        w2 = np.outer(self.node_weights, self.node_weights)
        if target == "uniform":
            values = _uniform(x, y)
        elif target == "bimodal":
            values = _bimodal(x, y)
        elif target == "ee-dd":
            values = _ee_dd(x, y, w2)
        else:
            raise ValueError(f"unknown target {target!r}; choose one of {sorted(TARGET_DENSITIES)}")
        values = values / float(np.sum(w2 * values))
        cx = np.cos(np.outer(self.nodes, self.wave))  # (Q, K)
        phik = (cx.T @ (w2 * values) @ cx) / self.h
        self._phik[target] = phik
        return phik

    def values(self, points: Array) -> Array:
        """F_k at points (P, 2) -> (P, K, K)."""
        cx = np.cos(np.outer(points[:, 0], self.wave))
        cy = np.cos(np.outer(points[:, 1], self.wave))
        return cx[:, :, None] * cy[:, None, :] / self.h

    def ck(self, trajectories: list[Array]) -> Array:
        """Pooled trapezoid time average of F_k over agents' sampled paths [(T_i, 2)]."""
        total = np.zeros((self.k, self.k))
        for path in trajectories:
            if path.shape[0] < 2:
                raise ValueError("each trajectory needs at least 2 samples")
            f = self.values(path)
            total += (0.5 * (f[0] + f[-1]) + f[1:-1].sum(axis=0)) / (path.shape[0] - 1)
        return total / len(trajectories)

    def error(self, trajectories: list[Array], target: str) -> float:
        """E = sum_k Lambda_k (c_k - phi_k)^2 of the pooled trajectories."""
        diff = self.ck(trajectories) - self.phik(target)
        return float(np.sum(self.lam * diff * diff))


def reflect(value: float) -> float:
    """Fold a coordinate into [0, 1] by mirroring at the walls."""
    value = math.fmod(abs(value), 2.0)
    return 2.0 - value if value > 1.0 else value


def oracle_smc(
    metric: IndependentMetric,
    target: str,
    starts: Array,
    duration: float,
    dt: float = 0.1,
    speed: float = 1.0,
    stalls: Sequence[tuple[float, float, int | None]] = (),
) -> list[Array]:
    """Centralized SMC from `starts` (N, 2): every agent sees all samples at once.

    `stalls`: (start s, length s, agent index or None for all): ticks at which the agent
    holds its last velocity instead of choosing one. Returns each agent's sampled path
    (T + 1, 2), t = 0, dt, ..., duration.
    """
    phik = metric.phik(target)
    lam_h = metric.lam / metric.h
    wave = metric.wave
    ticks = round(duration / dt)
    n = starts.shape[0]
    pos = np.array(starts, dtype=np.float64)
    paths = np.empty((ticks + 1, n, 2))
    paths[0] = pos
    # Trapezoid integral of all agents' F_k so far (agent-seconds), and the last samples.
    integral = np.zeros((metric.k, metric.k))
    last = metric.values(pos).sum(axis=0)
    held = np.tile([speed, 0.0], (n, 1))
    for tick in range(1, ticks + 1):
        elapsed = (tick - 1) * dt * n
        if elapsed > 0:
            deviation = integral - elapsed * phik
        else:
            deviation = metric.values(pos).sum(axis=0) - n * phik
        a = lam_h * deviation
        cx = np.cos(np.outer(pos[:, 0], wave))
        cy = np.cos(np.outer(pos[:, 1], wave))
        sx = -wave * np.sin(np.outer(pos[:, 0], wave))
        sy = -wave * np.sin(np.outer(pos[:, 1], wave))
        bx = np.einsum("pi,ij,pj->p", sx, a, cy)
        by = np.einsum("pi,ij,pj->p", cx, a, sy)
        norm = np.hypot(bx, by)
        t = (tick - 1) * dt
        for i in range(n):
            if any(
                a <= t + 1e-9 < a + length and (who is None or who == i)
                for a, length, who in stalls
            ):
                ux, uy = held[i]
            elif norm[i] > 1e-300:
                ux, uy = -speed * bx[i] / norm[i], -speed * by[i] / norm[i]
            else:
                ux, uy = speed, 0.0
            x, y = pos[i, 0] + dt * ux, pos[i, 1] + dt * uy
            # A velocity held through a wall comes back mirrored.
            held[i] = (-ux if not 0.0 <= x <= 1.0 else ux, -uy if not 0.0 <= y <= 1.0 else uy)
            pos[i, 0] = reflect(x)
            pos[i, 1] = reflect(y)
        now = metric.values(pos).sum(axis=0)
        integral += 0.5 * dt * (last + now)
        last = now
        paths[tick] = pos
    return [paths[:, i, :].copy() for i in range(n)]
