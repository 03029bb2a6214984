"""The local planner's hazards as one table: every candidate's clearance to every hazard.

`plan_motion` checks each rollout point against the field's edges, the zones near and the
peers' guesses. Here they are columns of one array (C, Q, S + 1), their clearance now (Q,)
and the clearance they need (Q,), in the planner's order: edges, zones, where the peers
would stop, where they say they go. The sums are taken over all columns at once, per
group where a sum's order matters (the soft closeness adds each group's sum in turn, as
the planner did hazard by hazard): the same numbers, a fraction of the numpy calls.
Pure numpy; lengths in the planner's unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["HazardTable", "Penetrations"]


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
    """clearance (C, Q, S + 1); now (Q,); needed (Q,); `groups`: the column bounds of each
    hazard as the planner summed them (edges, zones, peers stopping, peers' plans; empty
    ones left out), `statics`: the columns of edges and zones, `firm`: those and where the
    peers stop."""

    clearance: FloatArray
    now: FloatArray
    needed: FloatArray
    groups: tuple[tuple[int, int], ...]
    statics: int
    firm: int

    def current(self) -> float:
        """The worst clearance broken now (0 when none is)."""
        return max(0.0, float(np.max(self.needed - self.now)))

    def clear(self, soft_room: float) -> bool:
        """Whether the first candidate keeps every hazard's clearance plus `soft_room`."""
        margin = 1.0 - (self.clearance[0] - self.needed[:, None]) / soft_room
        return bool(np.all(margin <= 0.0))

    def penetrations(self, soft_room: float) -> Penetrations:
        """Every candidate's sums (see `Penetrations`)."""
        clearance, needed = self.clearance, self.needed
        now_pen = np.maximum(0.0, needed - self.now)  # (Q,)
        worst = np.max(np.maximum(0.0, needed[None, :, None] - clearance), axis=2)  # (C, Q)
        # Not worse than now: only what exceeds the current penetration counts.
        excess = np.maximum(0.0, worst - now_pen[None, :] - 1e-12)
        soft = np.clip(1.0 - (clearance - needed[None, :, None]) / soft_room, 0.0, 1.0)
        squares = np.max(soft, axis=2) ** 2  # (C, Q)
        closeness = np.zeros(len(clearance))
        for low, high in self.groups:
            closeness += np.sum(squares[:, low:high], axis=1)
        return Penetrations(
            penetration=np.max(excess, axis=1),
            fixed=np.max(excess[:, : self.statics], axis=1),
            firm=np.max(excess[:, : self.firm], axis=1),
            closeness=closeness,
            current=max(0.0, float(np.max(now_pen))),
        )
