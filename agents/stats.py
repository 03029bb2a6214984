"""Time-averaged statistics c_k of a trajectory, and the swarm's combination of them.

An agent's own c_k is an exact running time average of F_k along its trajectory: each tick
adds the trapezoid integral of F_k over the segment just driven, O(K^2) per tick, no
sampling. With a finite `memory` (seconds) the average forgets exponentially, so that
coverage keeps adapting after the task changes (the paper's persistent adaptation): the
statistics then represent an effective time `weight` that saturates at `memory`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from agents.basis import CosineBasis, FloatArray, check_points


class TimeAverage:
    """The running c_k of one trajectory.

    `start(x)` sets the first position with zero weight; each `add(x, dt)` extends the
    trajectory to `x` over `dt` seconds. `coefficients` (K, K) and `weight` (seconds) are
    what the agent shares.
    """

    def __init__(self, basis: CosineBasis, memory: float | None = None) -> None:
        if memory is not None and not (math.isfinite(memory) and memory > 0):
            raise ValueError(f"memory must be a positive number of seconds or None, got {memory!r}")
        self.basis = basis
        self.memory = memory
        self._integral = np.zeros(basis.shape)
        self._weight = 0.0
        self._last_values: FloatArray | None = None

    @property
    def weight(self) -> float:
        return self._weight

    @property
    def started(self) -> bool:
        return self._last_values is not None

    def start(self, position: object) -> None:
        # `values` checks the points (`check_points`): not twice.
        self._last_values = self.basis.values(position)[0]

    def add(self, position: object, dt: float) -> None:
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a finite number >= 0, got {dt!r}")
        values = self.basis.values(position)[0]
        if self._last_values is None:
            self._last_values = values
            return
        decay = 1.0 if self.memory is None else math.exp(-dt / self.memory)
        self._integral = decay * self._integral + (0.5 * dt) * (self._last_values + values)
        self._weight = decay * self._weight + dt
        self._last_values = values

    def coefficients(self) -> FloatArray:
        """c_k, shape (K, K); the current position's F_k while no time has passed."""
        if self._weight > 0:
            return self._integral / self._weight
        if self._last_values is not None:
            return self._last_values.copy()
        return np.zeros(self.basis.shape)

    def restore(self, coefficients: FloatArray, weight: float, position: object) -> None:
        """Continue from shared statistics (e.g. after a restart): (K, K), seconds, (2,)."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape != self.basis.shape:
            raise ValueError(f"coefficients must have shape {self.basis.shape}, got {c.shape}")
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"weight must be a finite number >= 0, got {weight!r}")
        self._integral = c * weight
        self._weight = float(weight)
        self.start(position)


def batch_time_average(basis: CosineBasis, positions: object, dt: float) -> FloatArray:
    """c_k of a sampled trajectory (P, 2) at spacing dt by the trapezoid rule: -> (K, K)."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    values = basis.values(check_points(positions))
    if values.shape[0] < 2:
        raise ValueError(f"need at least 2 positions, got {values.shape[0]}")
    integral = 0.5 * dt * (values[0] + values[-1]) + dt * values[1:-1].sum(axis=0)
    return integral / (dt * (values.shape[0] - 1))


def combine(parts: Iterable[tuple[FloatArray, float]]) -> tuple[FloatArray, float]:
    """The swarm's c_k: the time-weighted mean of (c_k (K, K), weight s) parts.

    Each agent counts by how much time its statistics represent, so a late joiner's few
    seconds do not weigh like another's hour. Returns (c_k, total weight). Parts with zero
    weight are ignored unless all are zero, then they count equally.
    """
    items = list(parts)
    if not items:
        raise ValueError("combine needs at least one part (the agent's own statistics)")
    weights = np.array([w for _, w in items], dtype=np.float64)
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError(f"weights must be finite and >= 0, got {weights.tolist()}")
    stacked = np.stack([np.asarray(c, dtype=np.float64) for c, _ in items])
    total = float(weights.sum())
    if total <= 0:
        return stacked.mean(axis=0), 0.0
    return np.tensordot(weights / total, stacked, axes=1), total
