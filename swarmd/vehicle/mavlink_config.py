"""Configuration of the MAVLink (ArduRover) driver."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from swarmd.vehicle.connection import Connection, parse_connection


class MavlinkConfig(BaseModel):
    """How one daemon talks to its rover's autopilot.

    `connection` takes what MAVProxy, pymavlink and QGroundControl users paste: see
    `swarmd.vehicle.connection` (`tcp:127.0.0.1:5760` for SITL, `/dev/ttyTHS1:921600` for a
    Jetson's UART to a Pixhawk, `udp://:14540`, ...); a device path without a baud uses `baud`.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    connection: str = "udpin:127.0.0.1:14550"
    baud: int = Field(default=115200, gt=0)
    # 245 is clear of GCSs (255, 254 conventionally) and of autopilots (1..).
    source_system: int = Field(default=245, ge=1, le=255)
    # MAV_COMP_ID_ONBOARD_COMPUTER.
    source_component: int = Field(default=191, ge=1, le=255)
    # None: the first autopilot heard (an autopilot HEARTBEAT, not a GCS, gimbal or companion).
    target_system: int | None = Field(default=None, ge=1, le=255)
    allow_arm: bool = False
    allow_mode_change: bool = True
    resume_policy: Literal["operator", "auto"] = "operator"
    # After an autopilot reboot: run setup again by itself ("resume") or wait for the operator.
    reboot_policy: Literal["resume", "operator"] = "resume"
    command_mode: Literal["velocity", "position"] = "velocity"
    # LOCAL_POSITION_NED, ATTITUDE and GLOBAL_POSITION_INT: the control loop's rate
    # (swarmd.defaults.RATE_HZ), so every tick sees a new fix. At 5 Hz every other tick
    # reused the last one (0.03-0.17 s old): its statistics counted that point twice and
    # the controller and the edge braking planned from where the rover had been. About
    # 1.2 kB/s on the link; `python -m tools.bench.ground_mavlink --vehicle replica
    # --telemetry-hz 5|10` (notes/h-mavcov-round4.md).
    telemetry_hz: float = Field(default=10.0, gt=0.0, le=50.0)
    link_timeout_s: float = Field(default=2.0, gt=0.0)
    heartbeat_hz: float = Field(default=1.0, gt=0.0, le=10.0)
    # What our HEARTBEAT says we are. A GCS type matters only where the autopilot's GCS
    # failsafe watches this sysid (SYSID_MYGCS / MAV_GCS_SYSID): it keys on the sysid.
    heartbeat_type: Literal["onboard_controller", "gcs"] = "onboard_controller"
    stop_action: Literal["hold", "zero_velocity"] = "hold"
    # Upload the workspace as an inclusion fence the autopilot enforces (FENCE_ACTION Hold),
    # read it back to verify, and keep it current (exclusion polygons: set_exclusion_zones).
    fence: bool = True
    # After the autopilot's fence held the rover (phase fence_breach, never a human override):
    # wait for the operator's resume, or run setup again by itself after fence_resume_s.
    fence_breach_policy: Literal["operator", "resume"] = "operator"
    fence_resume_s: float = Field(default=3.0, gt=0.0)
    # Vertices of one fence upload, the workspace's 4 included: the exclusions past it are
    # left out (the last first) and counted. The autopilot's fence storage is board-dependent
    # (ArduPilot logs fence totals in a byte, so never more than 255); one it refuses anyway
    # leaves the workspace's inclusion fence up alone (`swarmd.vehicle.rover_fence`).
    fence_max_points: int = Field(default=100, ge=4, le=255)
    # stop(): the stop budget. DO_SET_MODE HOLD goes out again every stop_retry_s until its
    # COMMAND_ACK or a HEARTBEAT showing HOLD, and close() keeps the link open that long at
    # most (a HOLD sent just before the link closes is lost: 0 of 3 on real rovers). On a
    # loaded machine one ACK took up to 1.2 s (notes/h-mav-round3.md); 3 s leaves systemd's
    # TimeoutStopSec (10 s, deploy/swarmd@.service) room for the rest of the shutdown.
    stop_ack_timeout_s: float = Field(default=3.0, gt=0.0, le=8.0)
    stop_retry_s: float = Field(default=0.25, gt=0.0, le=2.0)

    # No autopilot HEARTBEAT this long after start(): logged once (the driver keeps waiting);
    # not GUIDED + armed + a usable position this long after: logged once.
    connect_timeout_s: float = Field(default=10.0, gt=0.0)
    ready_timeout_s: float = Field(default=40.0, ge=0.0)
    # COMMAND_LONG: wait this long for COMMAND_ACK, send at most this many times.
    command_timeout_s: float = Field(default=1.0, gt=0.0)
    command_attempts: int = Field(default=3, ge=1, le=10)
    # Velocity targets: a target that would leave the workspace within this horizon is cut
    # (the control loop's step: it sends a fresh one every tick).
    boundary_horizon_s: float = Field(default=0.1, gt=0.0)
    # Position mode: aim at the point of path_en this far ahead; path_en holds one point per
    # path_step_s. A new target goes out only when it moved more than position_resend_m, or
    # after position_refresh_s (a lost UDP datagram would otherwise leave a stale target).
    position_lookahead_s: float = Field(default=1.0, gt=0.0)
    path_step_s: float = Field(default=0.1, gt=0.0)
    position_resend_m: float = Field(default=0.5, ge=0.0)
    position_refresh_s: float = Field(default=2.0, gt=0.0)

    @field_validator("connection")
    @classmethod
    def _check_connection(cls, value: str) -> str:
        parse_connection(value)  # raises ValueError naming what is wrong
        return value.strip()

    @model_validator(mode="after")
    def _check_baud(self) -> MavlinkConfig:
        self.endpoint()
        return self

    def endpoint(self) -> Connection:
        """The parsed connection (a device without a baud gets `baud`)."""
        return parse_connection(self.connection, self.baud)
