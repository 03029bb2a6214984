"""How long a robot has stood: the longest recent span it stayed near where the span began.

The local planner pushes a stalled robot on (`agents.local_planner`: after a grace its
yield margin shrinks and standing still costs more), so the count must not fall back to
zero while the robot is still in the jam. A count anchored at one point restarted when the
robot had crept `radius` from the anchor though it was still within `radius` of where it
stood a few seconds before (the bench's own measure of standing, `tools.bench.ground`):
seed 0 without zones, r04 at the west edge at 179.8 s, 4 s into its stand, lost the push,
its yield margin came back and only standing was lawful again (notes/h-stand/README.md).

The count here is the bench's: the earliest time t0 (within `memory` s) from which every
position since lies within `radius` of the position at t0. Pure: positions and times in,
no clock of its own.
"""

from __future__ import annotations

import math

__all__ = ["StallClock"]


class StallClock:
    """The stall count of one robot, fed its position at each tick.

    radius: how far (length unit) the robot may move and still count as standing;
    memory: the longest count (s) kept (older positions are dropped, so the count tops out
    there; the planner's push is at full weight long before).

    Raises ValueError for a radius or memory that is not a positive finite number.
    """

    def __init__(self, radius: float, memory: float = 10.0) -> None:
        for name, value in (("radius", radius), ("memory", memory)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"stall {name} must be a positive finite number, got {value!r}")
        self.radius = radius
        self.memory = memory
        # (t, x, y) of every earlier sample the robot has stayed within `radius` of since:
        # a sample left once can never again start a span, so it is dropped at once.
        self._starts: list[tuple[float, float, float]] = []

    def reset(self) -> None:
        """Forget every position (a new run, or a clock that went back)."""
        self._starts.clear()

    def update(self, position: tuple[float, float], now: float) -> float:
        """Seconds (<= memory) the robot has stayed within `radius` of where it was at the
        span's start, up to `now`; 0 when it has just moved on."""
        x, y = position
        starts = self._starts
        if starts and now < starts[-1][0]:
            starts.clear()
        oldest = now - self.memory
        r2 = self.radius * self.radius
        kept = [s for s in starts if s[0] >= oldest and (s[1] - x) ** 2 + (s[2] - y) ** 2 <= r2]
        kept.append((now, x, y))
        self._starts = kept
        return now - kept[0][0]
