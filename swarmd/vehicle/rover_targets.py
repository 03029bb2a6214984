"""GUIDED targets from the control loop's commands: SET_POSITION_TARGET_LOCAL_NED messages.

Velocity mode sends a target every tick (the autopilot stops 3 s after the last one); position
mode sends a point of the plan ahead only when it moved. Targets are bounded to the workspace.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.geodesy import EkfOrigin, GeoFrame, wrap_pi
from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.base import DriverCounters, VehicleCommand
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.model import VehicleModel
from swarmd.vehicle.tracker import Tracker
from swarmd.workspace import Workspace

ZERO_SPEED = 0.05

Pose = tuple[tuple[float, float], tuple[float, float], float, tuple[float, float], EkfOrigin | None]
"""position EN (m), velocity EN (m/s), heading (rad CCW from East), (lat, lon), EKF origin."""


class TargetBuilder:
    def __init__(
        self,
        config: MavlinkConfig,
        frame: GeoFrame,
        workspace: Workspace,
        counters: DriverCounters,
        model: VehicleModel | None = None,
    ) -> None:
        self.config = config
        self.tracker = Tracker(model or VehicleModel(), workspace)
        self.frame = frame
        self.workspace = workspace
        self.counters = counters
        self.t0 = 0.0
        self._last_position: tuple[float, float] | None = None
        self._last_position_at = -math.inf

    def forget(self) -> None:
        """The next position target goes out whatever the last one was."""
        self._last_position = None

    def _msg(
        self,
        target: tuple[int, int],
        now: float,
        mask: int,
        frame: int,
        pos: tuple[float, float] = (0.0, 0.0),
        vel: tuple[float, float] = (0.0, 0.0),
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ) -> Any:
        boot_ms = int((now - self.t0) * 1000) & 0xFFFFFFFF
        return mavlink2.MAVLink_set_position_target_local_ned_message(
            boot_ms,
            target[0],
            target[1],
            frame,
            mask,
            pos[0],
            pos[1],
            0.0,
            vel[0],
            vel[1],
            0.0,
            0.0,
            0.0,
            0.0,
            yaw,
            yaw_rate,
        )

    def hold_heading(
        self, target: tuple[int, int], here: tuple[float, float], heading: float, now: float
    ) -> Any:
        """Zero velocity at the current heading.

        Velocity (0, 0) alone would mean heading atan2(0, 0) = North, which a skid-steer rover
        turns to on the spot; giving the current heading holds it.
        """
        compass = math.radians(self.frame.compass_from_yaw(here[0], here[1], heading))
        self._last_position = None
        return self._msg(
            target, now, ar.MASK_VELOCITY_YAW, ar.MAV_FRAME_LOCAL_NED, yaw=wrap_pi(compass)
        )

    def follow(
        self,
        target: tuple[int, int],
        command: VehicleCommand,
        pose: Pose,
        now: float,
        age_s: float = 0.0,
    ) -> list[Any]:
        """The messages that express `command` (maybe none: an unchanged position target);
        `age_s` is how old the pose is (s)."""
        if self.config.command_mode == "position":
            return self._position(target, command, pose, now)
        return [self._velocity(target, command, pose, now, age_s)]

    def _velocity(
        self,
        target: tuple[int, int],
        command: VehicleCommand,
        pose: Pose,
        now: float,
        age_s: float,
    ) -> Any:
        pos_en, vel_en, heading, here, _ = pose
        ve, vn = command.velocity_en
        if not (math.isfinite(ve) and math.isfinite(vn)):
            self.counters.count("bad_command")
            return self.hold_heading(target, here, heading, now)
        tracked = self.tracker.track(command, pos_en, heading, now, vel_en, age_s)
        if tracked.velocity_en is None:
            # Turn rate + speed: ArduRover takes the speed's sign from vx, so say it in the
            # body frame, vx forward. Yaw rate is clockwise in NED, CCW in ours.
            return self._msg(
                target,
                now,
                ar.MASK_VELOCITY_YAW_RATE,
                ar.MAV_FRAME_BODY_NED,
                vel=(tracked.forward, 0.0),
                yaw_rate=-tracked.yaw_rate,
            )
        ve, vn = tracked.velocity_en
        if math.hypot(ve, vn) < ZERO_SPEED:
            return self.hold_heading(target, here, heading, now)
        v_north, v_east = self.frame.en_to_local_ne(here[0], here[1], ve, vn)
        return self._msg(
            target, now, ar.MASK_VELOCITY, ar.MAV_FRAME_LOCAL_NED, vel=(v_north, v_east)
        )

    def _position(
        self, target: tuple[int, int], command: VehicleCommand, pose: Pose, now: float
    ) -> list[Any]:
        pos_en, _, _, _, origin = pose
        assert origin is not None
        if command.path_en:
            k = max(0, math.ceil(self.config.position_lookahead_s / self.config.path_step_s) - 1)
            point = command.path_en[min(k, len(command.path_en) - 1)]
        else:
            t = self.config.position_lookahead_s
            point = (
                pos_en[0] + command.velocity_en[0] * t,
                pos_en[1] + command.velocity_en[1] * t,
            )
        if not (math.isfinite(point[0]) and math.isfinite(point[1])):
            self.counters.count("bad_command")
            return []
        point = (
            min(max(point[0], 0.0), self.workspace.width),
            min(max(point[1], 0.0), self.workspace.height),
        )
        last = self._last_position
        if (
            last is not None
            and math.dist(last, point) <= self.config.position_resend_m
            and now - self._last_position_at < self.config.position_refresh_s
        ):
            return []
        north, east = self.frame.ekf_ned_from_en(origin, *point)
        self._last_position = point
        self._last_position_at = now
        return [self._msg(target, now, ar.MASK_POSITION, ar.MAV_FRAME_LOCAL_NED, pos=(north, east))]
