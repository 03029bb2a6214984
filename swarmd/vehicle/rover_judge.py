"""Who changed the mode: a human, the autopilot's fence, or a reboot (a `RoverLink` mixin).

A mode change or disarm we did not ask for is only suspected at first (`_suspect_override`):
a reboot shows the same way (MANUAL, disarmed) and is no human's doing, so the next
time_boot_ms settles it (`_check_boot`); a HOLD while FENCE_STATUS reports a breach is the
fence's (`_settle`, `_on_fence_status`). `RoverLink` owns the state; this mixin holds the
rules.
"""

from __future__ import annotations

import logging
from typing import Any

from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.rover_breach import BreachWatch
from swarmd.vehicle.rover_fence import FenceSync
from swarmd.vehicle.rover_phases import Event, Phase

log = logging.getLogger("swarmd.vehicle.mavlink")


class OverrideJudge:
    """The judging of mode changes and disarms (see the module docstring)."""

    config: MavlinkConfig
    fence: FenceSync
    breach: BreachWatch
    phase: Phase
    mode: int | None
    armed: bool
    _mode_wanted: int | None
    _setup_saw_guided: bool
    _suspect: tuple[Event, str] | None
    _suspect_since: float
    _now: float
    _boot_ms: int | None
    _verify_boot: bool
    _override_at: float

    def fire(self, event: Event, why: str = "") -> bool:
        raise NotImplementedError

    def _forget_boot_state(self) -> None:
        raise NotImplementedError

    def _observe(self, mode: int | None, armed: bool | None) -> None:
        """A new view of the mode and arming state, from a HEARTBEAT or an accepted command."""
        if mode is not None and mode != self.mode:
            old = self.mode
            self.mode = mode
            if old is not None:
                log.info("mavlink: mode %s -> %s", ar.mode_name(old), ar.mode_name(mode))
            self._on_mode_change(mode)
        if armed is not None and armed != self.armed:
            self.armed = armed
            if not armed and self.phase is Phase.ACTIVE:
                self._suspect_override(Event.HUMAN_DISARM, "disarmed by someone else")
        if self.mode == ar.MODE_GUIDED and self.phase is Phase.SETUP:
            self._setup_saw_guided = True

    def _on_mode_change(self, new: int) -> None:
        if new == ar.MODE_INITIALISING:
            self.fire(Event.REBOOT, "mode INITIALISING")
            return
        ours = self._mode_wanted == new
        if ours:
            self._mode_wanted = None
        name = ar.mode_name(new)
        if self.phase is Phase.ACTIVE and new != ar.MODE_GUIDED:
            self._suspect_override(Event.HUMAN_MODE_CHANGE, f"mode changed to {name}")
        elif (
            self.phase is Phase.SETUP
            and self._setup_saw_guided
            and new != ar.MODE_GUIDED
            and not ours
        ):
            self._suspect_override(Event.HUMAN_MODE_CHANGE, f"mode changed to {name} during setup")
        elif (
            self.phase in (Phase.STOPPED, Phase.STOPPING)
            and new not in (ar.MODE_HOLD, ar.MODE_GUIDED)
            and not ours
        ):
            self._suspect_override(Event.HUMAN_MODE_CHANGE, f"mode changed to {name} while stopped")
        elif self.phase is Phase.FENCE and new != ar.MODE_HOLD and not ours:
            self._suspect_override(
                Event.HUMAN_MODE_CHANGE, f"mode changed to {name} after a breach"
            )

    def _suspect_override(self, event: Event, why: str) -> None:
        if self._suspect is None:
            self._suspect = (event, why)
            self._suspect_since = self._now

    def _check_boot(self, time_boot_ms: int) -> None:
        """Notice an autopilot restart (its clock went back); settle a suspected override."""
        rebooted = (
            self._boot_ms is not None and time_boot_ms + ar.REBOOT_BACKSTEP_MS < self._boot_ms
        )
        self._boot_ms = time_boot_ms
        self._verify_boot = False
        suspect, self._suspect = self._suspect, None
        if rebooted:
            if not self.fire(Event.REBOOT, "time_boot_ms went back"):
                self._forget_boot_state()
        elif suspect is not None:
            self._settle(suspect, waited=False)

    def _settle(self, suspect: tuple[Event, str], waited: bool) -> None:
        """Judge a mode change we did not ask for: a HOLD while the fence reports a breach is
        the fence's; while the fence is up and no FENCE_STATUS came since, wait for one (up
        to link_timeout_s, `tick`); anything else is a human's."""
        event, why = suspect
        hold = event is Event.HUMAN_MODE_CHANGE and self.mode == ar.MODE_HOLD
        if hold and self.breach.breached:
            self.fire(Event.FENCE_BREACH, f"HOLD with FENCE_STATUS breach {self.breach.count}")
            return
        fenced = self.config.fence and str(self.fence.stage) == "verified"
        if hold and fenced and not waited and not self.breach.heard_since(self._suspect_since):
            self._suspect = suspect  # the FENCE_STATUS that says why may still be on its way
            return
        self.fire(event, why)

    def _on_fence_status(self, msg: Any, now: float) -> None:
        new = self.breach.feed(msg, now)
        if not self.breach.breached:
            return
        if self._suspect is not None and self.mode == ar.MODE_HOLD:
            self._suspect = None
            self.fire(Event.FENCE_BREACH, f"HOLD with FENCE_STATUS breach {self.breach.count}")
        elif (
            new
            and self.phase is Phase.OVERRIDE
            and self.mode == ar.MODE_HOLD
            and now - self._override_at <= self.config.link_timeout_s
        ):
            # Judged a human's HOLD before this FENCE_STATUS came: it was the fence's.
            self.fire(Event.FENCE_BREACH, f"FENCE_STATUS breach {self.breach.count} after HOLD")
