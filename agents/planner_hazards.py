"""The local planner's hazards as one table: every candidate's least clearance to each.

`plan_motion` checks each rollout point against the field's edges, the zones near and the
peers' guesses. Here each hazard is a column of one array (C, Q): the least clearance
along each candidate's rollout (and its rest point), with the hazards' clearance now (Q,)
and the clearance they need (Q,), in the planner's order: edges, zones, where the peers
would stop, where they say they go. Every test and sum the planner makes of a clearance
is monotone in it (the hard term `max(0, need - c)`, the soft one
`clip(1 - (c - need) / room, 0, 1)`, each taken at its worst along the rollout), and
float rounding keeps monotone maps monotone, so the least clearance gives the worst
term exactly: the same numbers as point by point, from an array S + 1 times smaller.
The soft closeness adds each hazard group's sum in turn, as the planner did hazard by
hazard (a float sum's order matters). Pure numpy; lengths in the planner's unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["HazardTable", "Penetrations", "first_clear"]


def first_clear(first: list[FloatArray], needed: list[float], soft_room: float) -> bool:
    """Whether one candidate's least clearances (each hazard's (Q_h,), Q in all) keep every
    hazard's need (Q,) plus `soft_room`: no soft term, so no hard one either. In plain
    floats (a few dozen numbers: numpy's calls would cost more), the same arithmetic."""
    least = [c for column in first for c in column.tolist()]
    return all(1.0 - (c - n) / soft_room <= 0.0 for c, n in zip(least, needed, strict=True))


@dataclass(frozen=True)
class Penetrations:
    """Per candidate (C,): the worst penetration beyond the current one of every hazard, of
    the edges and zones alone (`fixed`), of those and where the peers stop (`firm`); the
    soft closeness (sum over hazards of the squared worst soft term) and the current
    penetration (a float: the worst clearance broken now)."""

    penetration: FloatArray
    fixed: FloatArray
    firm: FloatArray
    closeness: FloatArray
    current: float


@dataclass(frozen=True)
class HazardTable:
    """closest (C, Q): each candidate's least clearance to each hazard; now (Q,); needed
    (Q,); `groups`: the column bounds of each hazard as the planner summed them (edges,
    zones, peers stopping, peers' plans; empty ones left out), `statics`: the columns of
    edges and zones, `firm`: those and where the peers stop."""

    closest: FloatArray
    now: FloatArray
    needed: FloatArray
    groups: tuple[tuple[int, int], ...]
    statics: int
    firm: int

    def penetrations(self, soft_room: float) -> Penetrations:
        """Every candidate's sums (see `Penetrations`)."""
        closest, needed = self.closest, self.needed[None, :]
        now_pen = np.maximum(0.0, self.needed - self.now)  # (Q,)
        worst = np.maximum(0.0, needed - closest)  # (C, Q)
        # Not worse than now: only what exceeds the current penetration counts.
        excess = np.maximum(0.0, worst - now_pen[None, :] - 1e-12)
        squares = np.clip(1.0 - (closest - needed) / soft_room, 0.0, 1.0) ** 2  # (C, Q)
        closeness = np.zeros(len(closest))
        for low, high in self.groups:
            closeness += np.sum(squares[:, low:high], axis=1)
        return Penetrations(
            penetration=np.max(excess, axis=1),
            fixed=np.max(excess[:, : self.statics], axis=1),
            firm=np.max(excess[:, : self.firm], axis=1),
            closeness=closeness,
            current=max(0.0, float(np.max(now_pen))),
        )
