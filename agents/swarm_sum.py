"""The peers' part of the swarm's statistics as a running sum, with their predicted samples.

Each peer's message carries its integral I_p = w_p c_p (agent-seconds times F_k) at the time
it was sent and, optionally, its intended path. Between two messages from a peer, the sum
credits that peer with the samples its path predicts, one tick at a time, so the swarm's
statistic moves between messages as the peers really move, instead of jumping when a message
arrives. When the peer's next message arrives, its old integral and every predicted sample
credited so far are taken out and the new ones put in: the prediction never outlives the
truth by more than one message period.

Cost: a message costs O(L K^2) for a plan of L points; a tick costs O(K^2), whatever the
number of peers (predicted increments of all peers are pre-summed per future tick in a ring).
With a finite memory every part decays by exp(-dt / memory) per tick, as `TimeAverage` does;
what is taken out is taken out at exactly its decayed value.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from agents.basis import CosineBasis, FloatArray

__all__ = ["SwarmSum"]

# The reductions without ndarray.sum's and max's Python wrappers (the same ufunc reduce).
_add = np.add.reduce
_max = np.maximum.reduce

_SAFE_PRODUCT = sys.float_info.max / 4
"""Bound on |c| * weight * (K * K) under which neither a part's integral nor any sum of its
terms can overflow (a factor of 4 of room for the sums' rounding)."""


@dataclass
class SumPart:
    """One peer's share of the sum: its reported integral and its predicted increments."""

    integral: FloatArray  # (K, K), agent-seconds, as received
    weight: float  # seconds, as received
    tick: int  # the tick from which it has been decaying in the sum
    # The predicted path (P + 1, 2); segment i (points i - 1 to i, dt seconds) is credited at
    # tick + i. A snapshot keeps only the points, so that it stays small: the segments'
    # ticks and increments are kept in memory (`segments`) for the drop, and recomputed
    # from the points, to the same bits, when a restored part is taken out.
    points: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    segments: tuple[NDArray[np.int64], FloatArray] | None = None

    snapshot_exclude: ClassVar[tuple[str, ...]] = ("segments",)


class SwarmSum:
    """sum over peers of (integral, weight), updated per message and per tick.

    `receive(peer, c_k, weight, plan, tick)` replaces a peer's part; `drop(peer, tick)`
    removes it; `advance(tick)` moves the sum to tick `tick` (call once per tick, in order);
    `integral` (K, K) and `weight` (seconds) are the peers' totals at the last advance.

    Raises ValueError for shapes that do not match the basis or a non-positive dt / memory.
    """

    snapshot_exclude: ClassVar[tuple[str, ...]] = ("_slots", "_credited_weights")
    """Caches (made again, to the same values, as they are needed), not state."""

    def __init__(
        self, basis: CosineBasis, dt: float, memory: float | None, lookahead: int = 32
    ) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        if memory is not None and not (math.isfinite(memory) and memory > 0):
            raise ValueError(f"memory must be a positive number of seconds or None, got {memory!r}")
        if lookahead < 1:
            raise ValueError(f"lookahead must be >= 1 ticks, got {lookahead!r}")
        self.basis = basis
        self.dt = dt
        self.decay = 1.0 if memory is None else math.exp(-dt / memory)
        self.lookahead = lookahead
        shape = basis.shape
        self.integral = np.zeros(shape)
        self.weight = 0.0
        self._ring = np.zeros((lookahead, *shape))
        self._ring_weight = np.zeros(lookahead)
        self._tick = 0  # the tick the sum stands at
        self._parts: dict[str, SumPart] = {}
        self._slots: dict[tuple[int, int], NDArray[np.int64]] = {}
        """(first slot, count) -> the ring slots `ahead` sums, at most lookahead ** 2."""
        self._steps: dict[int, NDArray[np.int64]] = {}
        """P -> the ticks 1, ..., P - 1 after a part's own, as `np.arange` gives them."""
        # decay ** (E - j) at j, the factors a drop needs for parts up to E ticks old (the
        # same powers, to the bit, as `decay ** exponents` computes them one message at a
        # time, since np.power works element by element); a slice then is the factors.
        self._oldest = 4 * lookahead
        self._powers = self.decay ** np.arange(self._oldest, -1, -1, dtype=np.float64)
        self._credited_weights: dict[tuple[int, int], float] = {}
        """(first, count) -> dt * sum of `_powers[first : first + count]`: what a drop takes
        out of the weight for the segments credited so far, computed once per slice (the
        same sum, so the same bits; at most (4 * lookahead + 1) * lookahead entries)."""

    def __contains__(self, peer: str) -> bool:
        return peer in self._parts

    @property
    def peers(self) -> tuple[str, ...]:
        return tuple(sorted(self._parts))

    @property
    def finite(self) -> bool:
        """Whether the totals are finite (huge parts may overflow; then rebuild the sum)."""
        return math.isfinite(self.weight) and math.isfinite(float(_add(self.integral, None)))

    def clear(self) -> None:
        """Forget every part."""
        self._parts.clear()
        self.integral.fill(0.0)
        self.weight = 0.0
        self._ring.fill(0.0)
        self._ring_weight.fill(0.0)

    def _factor(self, since: int) -> float:
        """Decay over the ticks from `since` to now."""
        return self.decay ** max(self._tick - since, 0)

    def drop(self, peer: str) -> None:
        """Take a peer's part out of the sum (it timed out, left or is being replaced)."""
        part = self._parts.pop(peer, None)
        if part is None:
            return
        factor = self._factor(part.tick)
        self.integral -= factor * part.integral
        self.weight -= factor * part.weight
        if part.points.shape[0] >= 2:
            ticks, increments = part.segments or self._segments(part)
            # The ticks are part.tick + 1, + 2, ...: the first `count` have been credited
            # (what `np.searchsorted(ticks, self._tick, side="right")` finds).
            count = min(max(self._tick - part.tick, 0), ticks.shape[0])
            if count:
                # Credited at their ticks, decaying since. (`np.dot` of the flattened
                # increments is what `np.tensordot(factors, increments, axes=1)` computes.)
                # Segment i was credited at tick part.tick + 1 + i: its factor is decay **
                # (age - 1 - i), a slice of the table for a part not older than it holds.
                age = self._tick - part.tick
                if age <= self._oldest:
                    first = self._oldest - age + 1
                    factors = self._powers[first : first + count]
                    seconds = self._credited_weights.get((first, count))
                    if seconds is None:
                        seconds = self.dt * float(factors.sum())
                        self._credited_weights[(first, count)] = seconds
                else:
                    factors = self.decay ** (self._tick - ticks[:count]).astype(np.float64)
                    seconds = self.dt * float(factors.sum())
                credited = np.dot(factors[None, :], increments[:count].reshape(count, -1))
                self.integral -= credited.reshape(self.integral.shape)
                self.weight -= seconds
            if count < ticks.shape[0]:
                self._ring_add(int(ticks[count]), increments[count:], -1.0)
        if not self._parts:
            # Nothing left: clear rounding residue instead of carrying it forever.
            self.integral.fill(0.0)
            self.weight = 0.0
            self._ring.fill(0.0)
            self._ring_weight.fill(0.0)

    def receive(
        self,
        peer: str,
        coefficients: FloatArray,
        weight: float,
        plan: FloatArray | None = None,
    ) -> None:
        """Replace `peer`'s part by its new statistics, c_k (K, K) over `weight` seconds.

        `plan` (L, 2): the peer's intended positions, point 0 where it was when it sent, one
        point per tick after that. Segment i (points i - 1 to i) is credited at the i-th tick
        from now (the message is taken to be about one tick old when that tick runs), at
        most `lookahead` ticks ahead.
        """
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape != self.basis.shape:
            raise ValueError(f"coefficients must have shape {self.basis.shape}, got {c.shape}")
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"weight must be a finite number >= 0, got {weight!r}")
        integral = _finite_product(c, weight)
        kept_points = None
        if plan is not None:
            points = np.asarray(plan, dtype=np.float64)
            if points.ndim != 2 or points.shape[1] != 2:
                raise ValueError(f"plan must have shape (L, 2), got {points.shape}")
            kept = self.lookahead + 1
            unchecked = points.shape[0] < 2 or points.shape[0] > kept
            if unchecked and not np.isfinite(points).all():
                raise ValueError("plan must be finite")
            if points.shape[0] >= 2:
                # The basis checks the points it evaluates (finite), so they are not
                # checked twice.
                kept_points = points[:kept].copy()
        if kept_points is None:
            part = SumPart(integral, float(weight), self._tick)
        else:
            # Given its points at once: no empty default made only to be replaced.
            part = SumPart(integral, float(weight), self._tick, kept_points)
            part.segments = self._segments(part)
        # Checked in full: from here on nothing raises, so a refused part changes nothing.
        self.drop(peer)
        self.integral += part.integral
        self.weight += part.weight
        if part.segments is not None:
            ticks, increments = part.segments
            self._ring_add(int(ticks[0]), increments, 1.0)
        self._parts[peer] = part

    def _ring_add(self, first: int, increments: FloatArray, sign: float) -> None:
        """Add (`sign` 1) or take out (-1) the increments (P, K, K) of the consecutive ticks
        first, first + 1, ... in their ring slots, and dt each in the weights.

        P <= `lookahead`, so the slots are distinct: they are at most two slices of the
        ring, and adding through slices does per slot what `ring[ticks % lookahead] +=`
        does (the same additions, so the same bits), without the gather and scatter.
        """
        start = first % self.lookahead
        head = min(increments.shape[0], self.lookahead - start)
        ring, weights = self._ring, self._ring_weight
        if sign > 0:
            ring[start : start + head] += increments[:head]
            weights[start : start + head] += self.dt
            if head < increments.shape[0]:
                ring[: increments.shape[0] - head] += increments[head:]
                weights[: increments.shape[0] - head] += self.dt
        else:
            ring[start : start + head] -= increments[:head]
            weights[start : start + head] -= self.dt
            if head < increments.shape[0]:
                ring[: increments.shape[0] - head] -= increments[head:]
                weights[: increments.shape[0] - head] -= self.dt

    def _segments(self, part: SumPart) -> tuple[NDArray[np.int64], FloatArray]:
        """The ticks (P,) a part's predicted segments are credited at, and their increments
        (P, K, K): the trapezoid integral of F_k over each segment."""
        values = self.basis.values(part.points)
        increments = 0.5 * self.dt * (values[:-1] + values[1:])
        count = values.shape[0]
        steps = self._steps.get(count)
        if steps is None:
            steps = self._steps[count] = np.arange(1, count, dtype=np.int64)
        ticks = part.tick + steps
        return ticks, increments

    def ahead(self, ticks: int) -> tuple[FloatArray, float]:
        """The peers' predicted increments over the next `ticks` ticks: ((K, K), seconds)."""
        count = min(max(ticks, 0), self.lookahead - 1)
        start = (self._tick + 1) % self.lookahead
        slots = self._slots.get((start, count))
        if slots is None:
            # The same indices as `(tick + 1 + np.arange(count)) % lookahead`, made once per
            # (start, count): three numpy calls a tick fewer, the same gather and sums.
            slots = self._slots[(start, count)] = (start + np.arange(count)) % self.lookahead
        return _add(self._ring[slots], 0), float(_add(self._ring_weight[slots], None))

    def advance(self, tick: int) -> None:
        """Move to `tick`: decay, then credit every peer's predicted segment due then."""
        while self._tick < tick:
            self._tick += 1
            if self.decay != 1.0:
                self.integral *= self.decay
                self.weight *= self.decay
            slot = self._tick % self.lookahead
            self.integral += self._ring[slot]
            self.weight += float(self._ring_weight[slot])
            self._ring[slot] = 0.0
            self._ring_weight[slot] = 0.0
            if self.weight < 0.0:
                self.weight = 0.0


def _finite_product(c: FloatArray, weight: float) -> FloatArray:
    """c * weight (K, K) for a finite `weight` >= 0; ValueError unless it is finite.

    Commonly every |c| * weight lies far below overflow (a peer's c_k is bounded, its
    weight too): then the product is finite and cannot warn, and the largest magnitude (two
    numpy calls) is all the check, where `np.errstate` alone cost more than the product on
    the loop's thread (notes/h-tick-round8.md). Anything else (a NaN, an infinity, huge
    values) takes the full check.
    """
    largest = float(_max(np.abs(c), None))  # NaN or inf for a NaN or an infinity anywhere
    if largest * weight <= _SAFE_PRODUCT / c.size:
        return c * weight
    with np.errstate(over="ignore", invalid="ignore"):
        integral = c * weight
    # A NaN or an infinity anywhere makes the sum NaN or infinite (IEEE additions never
    # come back from either), so a finite sum is a finite array.
    if not math.isfinite(float(integral.sum())):
        raise ValueError("coefficients times weight must be finite")
    return integral
