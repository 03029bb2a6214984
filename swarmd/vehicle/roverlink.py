"""One rover's ArduRover autopilot, sans I/O: MAVLink messages in, MAVLink messages out.

`RoverLink` owns no socket, thread or clock: the driver (`swarmd.vehicle.mavlink`) feeds it
every parsed message (`feed`), calls `tick` every I/O turn, forwards the control loop's
commands (`command`, `stop`, `resume`), and sends whatever each call returns. Every call takes
`now` (seconds, monotonic) and returns a `LinkStep`: the messages to send and the phase.

Phases and what moves between them are in `TRANSITIONS` below, and nowhere else: handlers only
fire events. An event with no entry for the current phase changes nothing.

- waiting_for_autopilot: no autopilot HEARTBEAT yet (robots boot in any order).
- setup: may switch to GUIDED (`allow_mode_change`) and arm (`allow_arm`); active once GUIDED,
  armed, with a fresh position.
- active: targets go out on every `command`. A mode change away from GUIDED, or a disarm, that
  we did not ask for (RC switch, a GCS, a failsafe) is a human override.
- human_override: no targets, no mode changes, until `resume`; with resume_policy="auto" also
  when someone else puts it back in GUIDED (armed).
- stopping: HOLD asked for (and a zero-velocity target to brake at once), asked again every
  stop_retry_s until its COMMAND_ACK or a HEARTBEAT in HOLD (the driver closes the link only
  after that, bounded by stop_ack_timeout_s); stopped: after that. A later non-stop `command` goes
  back to setup, since the HOLD was ours to undo.
- link_lost: nothing heard for link_timeout_s; back to setup when it returns. A mode change
  seen on the way back is judged only once a time_boot_ms says whether the autopilot rebooted.
- fence_breach: the autopilot's own fence switched it to HOLD (a HOLD we did not ask for while
  FENCE_STATUS reports a breach, `rover_breach`): never a human override. No targets until
  `resume`, or with fence_breach_policy="resume" setup runs again by itself after
  fence_resume_s (the plan leads the rover out).
- autopilot_rebooted: time_boot_ms went back or the mode is INITIALISING. With
  reboot_policy="resume" setup runs again by itself once the autopilot is up; with "operator"
  it waits for `resume`. A reboot is never a human override.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.geodesy import GeoFrame
from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.base import DriverCounters, VehicleCommand, VehicleState
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.model import VehicleModel
from swarmd.vehicle.rover_breach import BreachWatch
from swarmd.vehicle.rover_commands import CommandQueue
from swarmd.vehicle.rover_fence import FENCE_MESSAGES, FenceSync, Polygon
from swarmd.vehicle.rover_identity import classify, source
from swarmd.vehicle.rover_judge import OverrideJudge
from swarmd.vehicle.rover_phases import SETUP_RETRY_S, TRANSITIONS, Event, LinkStep, Phase
from swarmd.vehicle.rover_targets import Pose, TargetBuilder
from swarmd.vehicle.rover_telemetry import BOOT_CLOCK_MESSAGES, Telemetry
from swarmd.workspace import Workspace

log = logging.getLogger("swarmd.vehicle.mavlink")

__all__ = ["SETUP_RETRY_S", "TRANSITIONS", "Event", "LinkStep", "Phase", "RoverLink"]


class RoverLink(OverrideJudge):
    """The MAVLink conversation with one ArduRover autopilot (see the module docstring)."""

    def __init__(
        self,
        config: MavlinkConfig,
        frame: GeoFrame,
        workspace: Workspace,
        counters: DriverCounters | None = None,
        model: VehicleModel | None = None,
    ) -> None:
        self.config = config
        self.frame = frame
        self.workspace = workspace
        self.counters = counters if counters is not None else DriverCounters()
        self.commands = CommandQueue(
            config.command_timeout_s, config.command_attempts, self.counters
        )
        self.targets = TargetBuilder(config, frame, workspace, self.counters, model)
        self.tm = Telemetry(frame, config.telemetry_hz, self.counters)
        self.fence = FenceSync(
            self.counters,
            config.command_timeout_s,
            config.command_attempts,
            config.fence_max_points,
        )
        self.breach = BreachWatch()
        self._fence_since = 0.0
        self._override_at = -math.inf
        if config.fence:
            self.set_fence_exclusions(())
        self.phase = Phase.WAITING
        self.target: tuple[int, int] | None = None
        self.mode: int | None = None
        self.armed = False
        self.last_rx: float | None = None
        self.override_reason = ""
        self.note = f"waiting for an autopilot on {config.connection}"
        self._started: float | None = None
        self._link_up = False
        self._boot_ms: int | None = None
        self._setup_saw_guided = False
        self._mode_wanted: int | None = None
        self._arm_wanted = False
        self._last_mode_try = -math.inf
        self._last_arm_try = -math.inf
        self._outbox: list[Any] = []
        self._next_heartbeat = 0.0
        # After the link comes back, setup waits for a time_boot_ms (was it a reboot?).
        self._verify_boot = False
        # A mode change or disarm we did not ask for, judged by the next time_boot_ms: a
        # reboot shows the same way at first (MANUAL, disarmed) and is no human's doing.
        self._suspect: tuple[Event, str] | None = None
        self._suspect_since = 0.0
        self._now = 0.0
        self._no_autopilot_logged = False

    # --- the table ------------------------------------------------------------------------

    def fire(self, event: Event, why: str = "") -> bool:
        """Apply one event through TRANSITIONS; True if the phase changed (or re-entered)."""
        new = TRANSITIONS[self.phase].get(event)
        if new is None:
            return False
        old = self.phase
        self.phase = new
        if old != new or event is Event.RESUME:
            log.info("mavlink: %s -> %s (%s%s)", old, new, event, f": {why}" if why else "")
            self._enter(new, old, event, why)
        return True

    def _enter(self, new: Phase, old: Phase, event: Event, why: str) -> None:
        if new is Phase.SETUP:
            self.override_reason = ""
            # Coming back from a lost link we knew the mode was GUIDED: a different mode now is
            # someone else's (or a reboot's, judged once time_boot_ms comes).
            self._setup_saw_guided = old is Phase.LINK_LOST or self.mode == ar.MODE_GUIDED
            self._verify_boot = old is Phase.LINK_LOST
            self._last_mode_try = self._last_arm_try = -math.inf
            self.targets.forget()
            self.note = why or str(event)
        elif new is Phase.ACTIVE:
            self.note = "commanding"
            self.override_reason = ""
            self.targets.forget()
        elif new is Phase.OVERRIDE:
            log.warning("mavlink: human override (%s): no more targets until resumed", why)
            self.counters.count("human_override")
            self.override_reason = why
            self._mode_wanted = None
            self._arm_wanted = False
            # Our own mode/arm requests still queued or being retried must not land after the
            # human took over.
            self.commands.cancel((ar.CMD_DO_SET_MODE, ar.CMD_ARM_DISARM))
            self._override_at = self._now
        elif new is Phase.FENCE:
            self.counters.count("fence_breach")
            self._fence_since = self._now
            self._mode_wanted = None
            self._arm_wanted = False
            self.commands.cancel((ar.CMD_DO_SET_MODE, ar.CMD_ARM_DISARM))
            self.override_reason = ""
            then = (
                f"setup again in {self.config.fence_resume_s:g} s"
                if self.config.fence_breach_policy == "resume"
                else "no more targets until resumed"
            )
            self.note = f"fence breach {self.breach.count}: the autopilot holds; {then}"
            log.warning("mavlink: the autopilot's fence holds the rover (%s): %s", why, then)
        elif new is Phase.STOPPING:
            self._begin_stop(braking=old is Phase.ACTIVE)
        elif new is Phase.LINK_LOST:
            self.counters.count("link_lost")
            log.warning(
                "mavlink: link lost (nothing from the autopilot for %.1f s)",
                self.config.link_timeout_s,
            )
        elif new is Phase.REBOOTED:
            self.counters.count("autopilot_reboot")
            log.warning("mavlink: autopilot restarted (%s); setup runs again", why)
            self._forget_boot_state()
            self.fence.restart()
        elif new is Phase.STOPPED and old is Phase.WAITING:
            self.note = "stopped before any autopilot was heard"

    # --- inputs ---------------------------------------------------------------------------

    def feed(self, msg: Any, now: float) -> LinkStep:
        """One parsed message from the link."""
        self._clock(now)
        self._handle(msg, now)
        return self._step(now)

    def tick(self, now: float) -> LinkStep:
        """Periodic work: our HEARTBEAT, the link watch, setup steps, command retries."""
        self._clock(now)
        if now >= self._next_heartbeat:
            self._outbox.append(self._heartbeat_msg())
            self._next_heartbeat = now + 1.0 / self.config.heartbeat_hz
        if self.target is None:
            assert self._started is not None
            if not self._no_autopilot_logged and now - self._started >= (
                self.config.connect_timeout_s
            ):
                self._no_autopilot_logged = True
                log.warning(
                    "mavlink: no autopilot HEARTBEAT on %s within %g s; still waiting",
                    self.config.connection,
                    self.config.connect_timeout_s,
                )
            return self._step(now)
        if self._suspect is not None and now - self._suspect_since > self.config.link_timeout_s:
            # No time_boot_ms came to say it was a reboot: a human's (or the fence's) after all.
            suspect, self._suspect = self._suspect, None
            self._settle(suspect, waited=True)
        if self._link_up and not self.link_alive(now):
            self._link_up = False
            self.fire(Event.LINK_TIMEOUT)
        if self._link_up:
            self._setup_step(now)
            self._outbox.extend(self.fence.tick(now, self._target()))
        return self._step(now)

    def command(self, command: VehicleCommand, now: float) -> LinkStep:
        """The control loop's command for this tick."""
        self._clock(now)
        if self.phase is Phase.STOPPED and not command.stop:
            self.fire(Event.DRIVE, "driving again after our stop")
        if self._suspect is not None:
            return self._step(now)
        if self.phase is Phase.ACTIVE and self.link_alive(now) and self.target is not None:
            if command.stop or not self.commanding(now):
                # Asked to stop, or blind (stale position, or no EKF origin for a position
                # target): halt in place rather than coast on the last target.
                self._outbox.append(self._hold_heading(now))
            else:
                age = now - self.tm.pos_time if self.tm.pos_time is not None else 0.0
                self._outbox.extend(
                    self.targets.follow(self._target(), command, self._pose(), now, age)
                )
        return self._step(now)

    def stop(self, now: float) -> LinkStep:
        """A controlled halt (HOLD, or a zero-velocity target); ignored under human override."""
        self._clock(now)
        if self.phase is Phase.OVERRIDE:
            # A human has the vehicle; switching it to HOLD would take it from them.
            log.info("mavlink: stop ignored under human override")
        else:
            self.fire(Event.STOP)
        return self._step(now)

    def resume(self, now: float) -> LinkStep:
        """The operator's explicit permission to drive again."""
        self._clock(now)
        self.fire(Event.RESUME, "operator resume")
        return self._step(now)

    def set_fence_exclusions(self, exclusions: Sequence[Sequence[tuple[float, float]]]) -> bool:
        """The workspace (inclusion) and these polygons (EN metres; exclusion) as the fence.

        True if the set changed: upload, enable and read-back run again.

        Raises:
            ValueError: a polygon with fewer than 3 vertices.
        """
        w, h = self.workspace.width, self.workspace.height
        corners = ((0.0, 0.0), (w, 0.0), (w, h), (0.0, h))

        def wgs84(polygon: Sequence[tuple[float, float]]) -> Polygon:
            return tuple(self.frame.to_wgs84(e, n) for e, n in polygon)

        return self.fence.want([wgs84(corners)], [wgs84(p) for p in exclusions])

    # --- views ----------------------------------------------------------------------------

    def link_alive(self, now: float) -> bool:
        return self.last_rx is not None and now - self.last_rx < self.config.link_timeout_s

    def fresh(self, now: float) -> bool:
        return self.tm.pos_time is not None and now - self.tm.pos_time < self.config.link_timeout_s

    def commanding(self, now: float) -> bool:
        if self.phase is not Phase.ACTIVE or not self.link_alive(now) or not self.fresh(now):
            return False
        if self._suspect is not None:
            return False
        return self.config.command_mode == "velocity" or self.tm.origin is not None

    def state(self, now: float, stamp_now: float) -> VehicleState:
        """The vehicle as the control loop sees it; `stamp_now` is the loop's clock at `now`."""
        link = self.link_alive(now)
        fresh = self.fresh(now)
        age = now - self.tm.pos_time if self.tm.pos_time is not None else 0.0
        lat, lon = self.tm.latlon if self.tm.latlon is not None else (None, None)
        return VehicleState(
            stamp=stamp_now - age,
            position_en=self.tm.pos_en if self.tm.pos_en is not None else (0.0, 0.0),
            velocity_en=self.tm.vel_en if fresh else (0.0, 0.0),
            heading=self.tm.heading,
            fresh=fresh,
            link=link,
            healthy=link and fresh,
            armed=self.armed,
            mode=ar.mode_name(self.mode),
            commanding=self.commanding(now),
            human_override=self.phase is Phase.OVERRIDE,
            lat=lat,
            lon=lon,
            detail=self.detail(now),
            phase=str(self.phase),
        )

    def detail(self, now: float) -> str:
        if self.last_rx is None:
            return self.note
        if not self.link_alive(now):
            return f"link lost {now - self.last_rx:.1f} s ago"
        if self.phase is Phase.OVERRIDE:
            return f"human override: {self.override_reason}"
        if self.phase is Phase.FENCE:
            return self.note
        if self.phase in (Phase.STOPPED, Phase.STOPPING):
            return f"{self.phase} ({self.config.stop_action})"
        if self.phase is Phase.REBOOTED:
            return "autopilot rebooted: " + (
                "waiting for it to come up"
                if self.config.reboot_policy == "resume"
                else "waiting for the operator"
            )
        if not self.fresh(now):
            return "no fresh position"
        return self.note

    # --- helpers --------------------------------------------------------------------------

    def _clock(self, now: float) -> None:
        self._now = now
        if self._started is None:
            self._started = now
            self.targets.t0 = now

    def _step(self, now: float) -> LinkStep:
        out = self._outbox
        self._outbox = []
        if self.target is not None:
            out.extend(self.commands.pump(now, self.target, self.link_alive(now)))
        return LinkStep(out, self.phase)

    def _target(self) -> tuple[int, int]:
        assert self.target is not None
        return self.target

    def _hold_heading(self, now: float) -> Any:
        return self.targets.hold_heading(self._target(), self._here(), self.tm.heading, now)

    def _here(self) -> tuple[float, float]:
        return self.tm.here()

    def _pose(self) -> Pose:
        assert self.tm.pos_en is not None
        return self.tm.pos_en, self.tm.vel_en, self.tm.heading, self._here(), self.tm.origin

    def _heartbeat_msg(self) -> Any:
        kind = (
            mavlink2.MAV_TYPE_GCS
            if self.config.heartbeat_type == "gcs"
            else mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
        )
        return mavlink2.MAVLink_heartbeat_message(
            kind, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
        )

    def _forget_boot_state(self) -> None:
        # The mode and arming we knew were the old boot's: the next HEARTBEAT tells.
        self.mode = None
        self.armed = False
        self.tm.forget_boot()
        self._mode_wanted = None
        self._arm_wanted = False
        self.commands.cancel((ar.CMD_DO_SET_MODE, ar.CMD_ARM_DISARM))
        self.breach.forget()
        self._request_intervals()

    def _position_usable(self, now: float) -> bool:
        return self.fresh(now) and (
            self.config.command_mode == "velocity" or self.tm.origin is not None
        )

    def _setup_step(self, now: float) -> None:
        if self.phase is Phase.REBOOTED:
            if self.config.reboot_policy == "resume" and self.mode not in (
                None,
                ar.MODE_INITIALISING,
            ):
                self.fire(Event.AUTOPILOT_UP, f"mode {ar.mode_name(self.mode)}")
            return
        if (
            self.phase is Phase.FENCE
            and self.config.fence_breach_policy == "resume"
            and now - self._fence_since >= self.config.fence_resume_s
        ):
            self.fire(Event.FENCE_RECOVER, "fence_breach_policy resume")
            return
        if (
            self.phase is Phase.OVERRIDE
            and self.config.resume_policy == "auto"
            and self.mode == ar.MODE_GUIDED
            and self.armed
        ):
            self.fire(Event.GUIDED_BY_OTHERS, "resume_policy auto")
            return
        if self.phase is not Phase.SETUP or self._verify_boot or self._suspect is not None:
            return
        if self._mode_wanted is not None and now - self._last_mode_try > 3.0:
            # Accepted but never seen in a HEARTBEAT (or lost): let the step run again.
            self._mode_wanted = None
        if not self._position_usable(now):
            self.note = (
                "waiting for the EKF origin"
                if self.tm.pos_time is not None
                else "waiting for a position"
            )
            return
        if self.mode != ar.MODE_GUIDED:
            if not self.config.allow_mode_change:
                self.note = "waiting for someone to select GUIDED"
            elif self._mode_wanted is None and now - self._last_mode_try >= SETUP_RETRY_S:
                log.info("mavlink: switching %s -> GUIDED", ar.mode_name(self.mode))
                self._request_mode(ar.MODE_GUIDED, now)
                self.note = "switching to GUIDED"
            return
        if not self.armed:
            if not self.config.allow_arm:
                self.note = "waiting for someone to arm"
            elif self.tm.prearm_ok is False:
                self.note = "waiting for the pre-arm checks"
            elif not self._arm_wanted and now - self._last_arm_try >= SETUP_RETRY_S:
                log.info("mavlink: arming")
                self._request_arm(now)
                self.note = "arming"
            return
        self.fire(Event.READY)

    def _begin_stop(self, braking: bool) -> None:
        if self.target is None:
            self.fire(Event.STOP_DONE, "no autopilot to stop")
            return
        if self.config.stop_action == "hold" and self.config.allow_mode_change:

            def done(result: int | None) -> None:
                if result == mavlink2.MAV_RESULT_ACCEPTED:
                    self._observe(ar.MODE_HOLD, None)
                elif self.phase is Phase.STOPPING:
                    log.warning("mavlink: HOLD refused or unanswered; zero-velocity target")
                    self._outbox.append(self._hold_heading(self._now))
                self.fire(Event.STOP_DONE, "HOLD " + ("acknowledged" if result == 0 else "failed"))

            # Brake now, whatever the mode change takes (GUIDED stops on a zero target).
            if braking:
                self._outbox.append(self._hold_heading(self._now))
            self._mode_wanted = ar.MODE_HOLD
            # Sent again every stop_retry_s until its ACK or a HEARTBEAT in HOLD: on a loaded
            # machine one answer can take a second (notes/h-mav-round3.md); the driver closes
            # the link stop_ack_timeout_s after asking at the latest.
            retry = self.config.stop_retry_s
            self.commands.cancel((ar.CMD_DO_SET_MODE,))
            self.commands.submit(
                ar.CMD_DO_SET_MODE,
                (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ar.MODE_HOLD),
                "mode HOLD",
                done,
                timeout_s=retry,
                max_attempts=max(1, math.floor(self.config.stop_ack_timeout_s / retry)),
            )
        else:
            self._outbox.append(self._hold_heading(self._now))
            self.fire(Event.STOP_DONE, "zero-velocity target sent")

    def _request_intervals(self) -> None:
        for msgid in ar.TELEMETRY:
            self.commands.submit(
                ar.CMD_SET_MESSAGE_INTERVAL,
                (msgid, 1e6 / self.config.telemetry_hz),
                f"interval {msgid} at {self.config.telemetry_hz:g} Hz",
            )
        self.commands.submit(
            ar.CMD_SET_MESSAGE_INTERVAL,
            (ar.ORIGIN_MSG_ID, 1e6 / ar.ORIGIN_HZ),
            "interval GPS_GLOBAL_ORIGIN",
        )
        if self.config.fence:
            # How a HOLD of the fence's own is told from a human's (`rover_breach`).
            self.commands.submit(
                ar.CMD_SET_MESSAGE_INTERVAL,
                (ar.FENCE_STATUS_MSG_ID, 1e6 / self.config.telemetry_hz),
                "interval FENCE_STATUS",
            )

    def _request_mode(self, mode: int, now: float) -> None:
        self._mode_wanted = mode
        self._last_mode_try = now

        def done(result: int | None) -> None:
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                # ArduPilot ACKs DO_SET_MODE only after set_mode() succeeded, and a HEARTBEAT
                # sent after the ACK carries the new mode: no need to wait up to 1 s for it.
                self._observe(mode, None)
            elif self._mode_wanted == mode:
                self._mode_wanted = None

        # MAV_CMD_DO_SET_MODE: param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode.
        self.commands.submit(
            ar.CMD_DO_SET_MODE,
            (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
            f"mode {ar.mode_name(mode)}",
            done,
        )

    def _request_arm(self, now: float) -> None:
        self._arm_wanted = True
        self._last_arm_try = now

        def done(result: int | None) -> None:
            self._arm_wanted = False
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                self._observe(None, True)

        # param1 1 = arm; param2 stays 0: never force (ARM_FORCE_MAGIC) past the pre-arm checks.
        self.commands.submit(ar.CMD_ARM_DISARM, (1.0, 0.0), "arm", done)

    # --- incoming -------------------------------------------------------------------------

    def _handle(self, msg: Any, now: float) -> None:
        reject = classify(msg, self.target, self.config)
        if reject is not None:
            self.counters.count(reject)
            return
        kind = msg.get_type()
        if self.target is None:
            self.target = source(msg)
            log.info(
                "mavlink: autopilot sysid %d compid %d (type %d, autopilot %d)",
                *self.target,
                msg.type,
                msg.autopilot,
            )
            self.fire(Event.AUTOPILOT_HEARD, f"sysid {self.target[0]}")
        if not self._link_up:
            self._link_up = True
            if self.last_rx is not None:
                log.info("mavlink: link back after %.1f s", now - self.last_rx)
                self.fire(Event.LINK_BACK)
            # Rates last until the autopilot restarts, but it may have restarted meanwhile.
            self._request_intervals()
        self.last_rx = now
        handler = self._HANDLERS.get(kind)
        if kind in FENCE_MESSAGES:
            self._outbox.extend(self.fence.feed(msg, now, self._target()))
        elif handler is not None:
            handler(self, msg, now)
        elif self.tm.handle(kind, msg, now) and kind in BOOT_CLOCK_MESSAGES:
            # Only a message the telemetry took (a NaN position proves nothing).
            self._check_boot(int(msg.time_boot_ms))

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            self.counters.count("other_component")
            return
        self._observe(
            int(msg.custom_mode), bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        )
        if self.phase is Phase.STOPPING and self.mode == ar.MODE_HOLD:
            # The autopilot holds: its ACK was lost or is late, the HOLD landed all the same.
            self.commands.cancel((ar.CMD_DO_SET_MODE,))
            self.fire(Event.STOP_DONE, "HOLD seen in a HEARTBEAT")

    def _on_ack(self, msg: Any, now: float) -> None:
        self.commands.on_ack(msg, now, self.config.source_system)

    def _on_reached(self, msg: Any, now: float) -> None:
        log.debug("mavlink: position target reached")

    _HANDLERS: ClassVar[dict[str, Callable[[RoverLink, Any, float], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "COMMAND_ACK": _on_ack,
        "MISSION_ITEM_REACHED": _on_reached,
        "FENCE_STATUS": OverrideJudge._on_fence_status,
    }
