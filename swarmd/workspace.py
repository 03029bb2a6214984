"""Local metres <-> workspace units.

The swarm's workspace is an axis-aligned rectangle in the local East-North plane, `width` m
along East and `height` m along North, its south-west corner at the local origin. Workspace
units scale it so the longer side is 1: a point (e, n) in metres is (e, n) / max(width, height)
in units, and the workspace is [0, L1] x [0, L2] with max(L1, L2) = 1. Speeds scale the same
way. WGS84 enters through `swarmd.geodesy`, which maps latitude/longitude to these metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Workspace:
    width: float
    height: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"workspace {name} must be a positive number of metres, got {value!r}"
                )

    @property
    def scale(self) -> float:
        """Workspace units per metre."""
        return 1.0 / max(self.width, self.height)

    @property
    def lengths(self) -> tuple[float, float]:
        """(L1, L2), the workspace's side lengths in units; the longer is 1."""
        return (self.width * self.scale, self.height * self.scale)

    def to_units(self, position_en: tuple[float, float]) -> tuple[float, float]:
        return (position_en[0] * self.scale, position_en[1] * self.scale)

    def to_metres(self, position: tuple[float, float]) -> tuple[float, float]:
        return (position[0] / self.scale, position[1] / self.scale)

    def speed_to_units(self, metres_per_second: float) -> float:
        return metres_per_second * self.scale

    def speed_to_metres(self, units_per_second: float) -> float:
        return units_per_second / self.scale

    def contains(self, position: tuple[float, float], margin: float = 0.0) -> bool:
        """Whether a point in workspace units lies inside, allowing `margin` units outside."""
        l1, l2 = self.lengths
        x, y = position
        return -margin <= x <= l1 + margin and -margin <= y <= l2 + margin

    def clamp(self, position: tuple[float, float]) -> tuple[float, float]:
        l1, l2 = self.lengths
        return (min(max(position[0], 0.0), l1), min(max(position[1], 0.0), l2))
