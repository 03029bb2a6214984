"""The ergodic forcing along a plan, from the predicted swarm deviation S_k (see
`agents.ergodic`)."""

from __future__ import annotations

import math

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.checks import Inputs

__all__ = ["Forcing", "Terms"]

# The reductions without ndarray.sum's wrapper (this runs every tick on tiny arrays).
_add = np.add.reduce
_max = np.maximum.reduce
_min = np.minimum.reduce

# Weights of the swarm's c_k, phi_k and the others' recent rate in S_k.
Terms = tuple[float, float, float]


class Forcing:
    """sum_k Lambda_k M_k(t_i) dF_k/dx at the H points where the plan starts each step.

    M_k(t_i) = sum_{j >= i} S_k(t_j) (times dt): the sensitivity of the horizon-integrated cost
    to the agent's statistics at t_i. S_k(t_j) is the swarm's deviation now, plus this agent's
    predicted contribution (trapezoid increments, as `TimeAverage` adds them), plus the
    others' predicted contribution, minus the target's share of all those seconds.

    Everything in S_k(t_j) is linear in a few (K, K) arrays: this agent's F_k(x_l) along the
    plan, the swarm's c_k, phi_k and the others' recent rate. So all M_k(t_i) come from one
    matrix product mix (H, H + 3) @ rows (H + 3, K^2), where only the last three columns of
    mix change from tick to tick (they carry the weights and the agent count). Everything
    works in h_k-scaled units (F_k h_k is a plain product of cosines); all buffers are
    allocated once.
    """

    # Rows after the H rows of F(x_l): the swarm's c_k, phi_k, the others' recent rate.
    SWARM, TARGET, RATE = range(3)

    def __init__(
        self, basis: CosineBasis, dt: float, horizon: int, current_extra: float = 0.0
    ) -> None:
        h, k = horizon, basis.k
        self.dt = dt
        self.horizon = horizon
        self.k = k
        self.wave = np.stack([basis.wave[0], basis.wave[1]])  # (2, K)
        self.norms = np.ascontiguousarray(basis.norms.reshape(k * k))
        self.contract = np.ascontiguousarray((basis.weights / basis.norms**2).reshape(k * k))
        # trapezoid[j, l]: the weight of F(x_l) in this agent's integral over [t_0, t_j].
        trapezoid = np.zeros((h, h))
        for j in range(1, h):
            trapezoid[j, 0] += 0.5
            trapezoid[j, 1:j] += 1.0
            trapezoid[j, j] += 0.5
        # The current sample counts `current_extra` x dt more than the trapezoid gives it, at
        # every t_j (the caller owes phi_k for those seconds in the weights it passes).
        trapezoid[:, 0] += current_extra
        tail = np.triu(np.ones((h, h)))  # tail[i, j] = 1 for j >= i: the sum over t_j >= t_i
        steps = np.arange(h, dtype=np.float64)
        self.count = h - steps  # how many t_j >= t_i
        self.elapsed = dt * (tail @ steps)  # sum over t_j >= t_i of (t_j - t_0)
        self.mix = np.zeros((h, h + 3))
        self.mix[:, :h] = dt * (tail @ trapezoid)
        self.time_terms = np.stack([self.count, self.elapsed], axis=1)  # (H, 2)
        self.coefficients = np.empty((2, 3))
        self.rows = np.zeros((h + 3, k * k))  # finite from the start: a zero weight times NaN
        self.angles = np.empty((h, 2, k))
        self.cos = np.empty((h, 2, k))
        self.sin = np.empty((h, 2, k))
        self.m = np.empty((h, k * k))
        self.partial = np.empty((h, 2, k))
        self.gradient = np.empty((h, 2))

    def load(self, inputs: Inputs) -> None:
        """Take this tick's swarm statistics and target."""
        h = self.horizon
        np.multiply(inputs.swarm.reshape(-1), self.norms, out=self.rows[h + self.SWARM])
        np.multiply(inputs.phik.reshape(-1), self.norms, out=self.rows[h + self.TARGET])

    @property
    def rate_row(self) -> FloatArray:
        """Where `PeerNews` writes the others' rate, h_k-scaled, (K^2,)."""
        return self.rows[self.horizon + self.RATE]

    def __call__(self, points: FloatArray, weights: Terms, shares: Terms) -> FloatArray:
        """Forcing (H, 2) at points (H, 2).

        The extra rows enter M_k(t_i) as count_i * weights + elapsed_i * shares, where count_i
        and elapsed_i are the number of t_j >= t_i and the sum of their (t_j - t_0): the
        deviation now is counted at every t_j, the per-second terms in proportion to time.
        The result is normalized to a largest component of 1 (or is all zero), see
        `ErgodicController`.
        """
        h, k = self.horizon, self.k
        coefficients = self.coefficients
        coefficients[:] = (weights, shares)
        np.matmul(self.time_terms, coefficients, out=self.mix[:, h:])
        np.multiply(points.reshape(h, 2, 1), self.wave, out=self.angles)
        np.cos(self.angles, out=self.cos)
        np.sin(self.angles, out=self.sin)
        self.sin *= self.wave
        cx = self.cos[:, 0, :]
        cy = self.cos[:, 1, :]
        np.multiply(cx[:, :, None], cy[:, None, :], out=self.rows[:h].reshape(h, k, k))
        m = self.m
        np.matmul(self.mix, self.rows, out=m)
        m *= self.contract
        m3 = m.reshape(h, k, k)
        partial = self.partial
        # sum_ab dcos_x[a] M[a, b] cos_y[b] and sum_ab cos_x[a] M[a, b] dcos_y[b], per point.
        np.matmul(m3, cy[:, :, None], out=partial[:, 0, :, None])
        np.matmul(cx[:, None, :], m3, out=partial[:, 1, None, :])
        partial *= self.sin
        g = self.gradient
        _add(partial, 2, out=g)
        # d cos(a x)/dx = -a sin(a x); normalization makes dt a pure convention here.
        scale = max(float(_max(g, None)), -float(_min(g, None)))
        if scale > 0.0 and math.isfinite(scale):
            g *= -1.0 / scale
        else:
            g.fill(0.0)
        return g
