"""The daemon's tick schedule: absolute slots origin + n * period on the monotonic clock.

A tick that ends past the next slot is late: the loop ticks at once for the latest slot
already due and is then back on the schedule. The slots in between are skipped, not burst
through; the core credits the time they stood for (`ControlStep.tick` indexes its ticks by
the clock), and the vehicle drove it under the last command. A schedule re-anchored at each
overrun drifted instead, and the peers' predicted samples were credited per tick run.
"""

from __future__ import annotations

import math

__all__ = ["next_slot"]


def next_slot(origin: float, period: float, slot: int, end: float) -> tuple[int, bool]:
    """The slot of the next tick on the schedule origin + n * period (seconds), after the
    tick of `slot` ended at `end`, and whether that tick is late: (slot + 1, False) while
    slot + 1 is still ahead, else (the latest slot already due, True)."""
    if end <= origin + (slot + 1) * period:
        return slot + 1, False
    return max(slot + 1, math.floor((end - origin) / period)), True
