"""What the autopilot says about its own fence, sans I/O: FENCE_STATUS in, breached or not.

ArduRover enforces the fence by itself (`Rover::fence_check`): a new breach while armed
switches to the FENCE_ACTION mode (Hold here) with the reason FENCE_BREACHED. On the link that
looks exactly like someone switching to HOLD, so the driver asks for FENCE_STATUS (streamed
only while the fence is enabled, `GCS_MAVLINK::send_fence_status`) and judges a HOLD it did
not ask for by it: breached means the fence acted, not a human.
"""

from __future__ import annotations

from typing import Any

__all__ = ["BreachWatch"]


class BreachWatch:
    """The latest FENCE_STATUS: breached or not, how many breaches, when it was heard."""

    def __init__(self) -> None:
        self.breached = False
        self.count = 0
        """The autopilot's breach counter (FENCE_STATUS.breach_count)."""
        self.breach_type = 0
        """MAVLink FENCE_BREACH: 0 none, 1 minimum altitude, 2 maximum altitude, 3 boundary."""
        self.heard_at: float | None = None
        """When the last FENCE_STATUS came (monotonic seconds); None: never since boot."""

    def feed(self, msg: Any, now: float) -> bool:
        """Take one FENCE_STATUS; True if it reports a breach that was not reported before."""
        breached = bool(msg.breach_status)
        count = int(msg.breach_count)
        new = breached and (not self.breached or count != self.count)
        self.breached = breached
        self.count = count
        self.breach_type = int(msg.breach_type)
        self.heard_at = now
        return new

    def heard_since(self, when: float) -> bool:
        return self.heard_at is not None and self.heard_at >= when

    def forget(self) -> None:
        """The autopilot restarted: what it said about its fence was the old boot's."""
        self.breached = False
        self.count = 0
        self.breach_type = 0
        self.heard_at = None
