"""The daemon's tick schedule: absolute slots origin + n * period on the monotonic clock.

A tick that ends past the next slot is late: the loop ticks at once for the latest slot
already due and is then back on the schedule. The slots in between are skipped, not burst
through; the core credits the time they stood for (`ControlStep.tick` indexes its ticks by
the clock), and the vehicle drove it under the last command. A schedule re-anchored at each
overrun drifted instead, and the peers' predicted samples were credited per tick run.
"""

from __future__ import annotations

import math

__all__ = ["RECOMPOSE_SPACING", "next_slot"]

RECOMPOSE_SPACING = 0.25
"""Between ticks, phi is recomposed at most once per this share of a tick period
(`AgentCore._books_changed`), so an event that lands soon after another waits at most that
long for the next change, or for the tick: one recompose per tick interval made it wait for
the tick and its control step (notes/h-events-round5.md). A flood pays at most
1 + 1 / RECOMPOSE_SPACING recomposes between two ticks (and the tick's own), 0.12 ms each
without zones."""


def next_slot(origin: float, period: float, slot: int, end: float) -> tuple[int, bool]:
    """The slot of the next tick on the schedule origin + n * period (seconds), after the
    tick of `slot` ended at `end`, and whether that tick is late: (slot + 1, False) while
    slot + 1 is still ahead, else (the latest slot already due, True)."""
    if end <= origin + (slot + 1) * period:
        return slot + 1, False
    return max(slot + 1, math.floor((end - origin) / period)), True
