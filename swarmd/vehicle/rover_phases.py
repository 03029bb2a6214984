"""The phases of the MAVLink conversation with one ArduRover autopilot, and their table.

`TRANSITIONS` is the only place a phase changes (`RoverLink.fire`); the module docstring
of `swarmd.vehicle.roverlink` says what each phase means. `LinkStep` is what every call
into the link returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

__all__ = ["SETUP_RETRY_S", "TRANSITIONS", "Event", "LinkStep", "Phase"]


class Phase(StrEnum):
    WAITING = "waiting_for_autopilot"
    SETUP = "setup"
    ACTIVE = "active"
    OVERRIDE = "human_override"
    STOPPING = "stopping"
    STOPPED = "stopped"
    LINK_LOST = "link_lost"
    REBOOTED = "autopilot_rebooted"
    FENCE = "fence_breach"


class Event(StrEnum):
    AUTOPILOT_HEARD = "autopilot heard"
    READY = "GUIDED, armed, position"
    HUMAN_MODE_CHANGE = "mode changed by someone else"
    HUMAN_DISARM = "disarmed by someone else"
    GUIDED_BY_OTHERS = "put back in GUIDED by someone else"
    STOP = "stop asked"
    STOP_DONE = "HOLD acknowledged (or refused, or no ACK)"
    DRIVE = "driving asked after our stop"
    RESUME = "operator resume"
    LINK_TIMEOUT = "nothing heard"
    LINK_BACK = "heard again"
    REBOOT = "autopilot rebooted"
    AUTOPILOT_UP = "autopilot up after its reboot"
    FENCE_BREACH = "the autopilot's fence holds it"
    FENCE_RECOVER = "fence_breach_policy resume"


P, E = Phase, Event
TRANSITIONS: dict[Phase, dict[Event, Phase]] = {
    P.WAITING: {E.AUTOPILOT_HEARD: P.SETUP, E.STOP: P.STOPPED},
    P.SETUP: {
        E.READY: P.ACTIVE,
        E.HUMAN_MODE_CHANGE: P.OVERRIDE,
        E.STOP: P.STOPPING,
        E.LINK_TIMEOUT: P.LINK_LOST,
        E.REBOOT: P.REBOOTED,
        E.RESUME: P.SETUP,
        E.FENCE_BREACH: P.FENCE,
    },
    P.ACTIVE: {
        E.FENCE_BREACH: P.FENCE,
        E.HUMAN_MODE_CHANGE: P.OVERRIDE,
        E.HUMAN_DISARM: P.OVERRIDE,
        E.STOP: P.STOPPING,
        E.LINK_TIMEOUT: P.LINK_LOST,
        E.REBOOT: P.REBOOTED,
    },
    # FENCE_BREACH here: a HOLD first taken for a human's turns out to be the fence's.
    P.OVERRIDE: {E.RESUME: P.SETUP, E.GUIDED_BY_OTHERS: P.ACTIVE, E.FENCE_BREACH: P.FENCE},
    P.FENCE: {
        E.RESUME: P.SETUP,
        E.FENCE_RECOVER: P.SETUP,
        E.HUMAN_MODE_CHANGE: P.OVERRIDE,
        E.HUMAN_DISARM: P.OVERRIDE,
        E.STOP: P.STOPPING,
        E.LINK_TIMEOUT: P.LINK_LOST,
        E.REBOOT: P.REBOOTED,
    },
    P.STOPPING: {
        E.STOP_DONE: P.STOPPED,
        E.HUMAN_MODE_CHANGE: P.OVERRIDE,
        E.RESUME: P.SETUP,
        E.REBOOT: P.STOPPED,
    },
    P.STOPPED: {
        E.DRIVE: P.SETUP,
        E.RESUME: P.SETUP,
        E.HUMAN_MODE_CHANGE: P.OVERRIDE,
    },
    P.LINK_LOST: {
        E.LINK_BACK: P.SETUP,
        E.STOP: P.STOPPING,
        E.REBOOT: P.REBOOTED,
        E.RESUME: P.LINK_LOST,
    },
    P.REBOOTED: {
        E.AUTOPILOT_UP: P.SETUP,
        E.RESUME: P.SETUP,
        E.STOP: P.STOPPING,
    },
}
del P, E

# Between two attempts at the same setup step (mode change, arming) after one failed.
SETUP_RETRY_S = 2.0


@dataclass(frozen=True)
class LinkStep:
    """What one call into the link produced: messages to send (in order) and the phase."""

    messages: list[Any]
    phase: Phase
