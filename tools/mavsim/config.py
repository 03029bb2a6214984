"""The simulated rover's settings, its snapshot and ArduRover's mode numbers.

Defaults follow ArduRover's parameters where it has one (see `tools.mavsim.sim`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmd.geodesy import GeoFrame
from tools.mavsim import physics

# Rover custom modes (Rover/mode.h Mode::Number).
MANUAL, ACRO, STEERING, HOLD, LOITER, FOLLOW, SIMPLE = 0, 1, 3, 4, 5, 6, 7
AUTO, RTL, SMART_RTL, GUIDED, INITIALISING = 10, 11, 12, 15, 16
MODE_NAMES = {
    MANUAL: "MANUAL",
    ACRO: "ACRO",
    STEERING: "STEERING",
    HOLD: "HOLD",
    LOITER: "LOITER",
    FOLLOW: "FOLLOW",
    SIMPLE: "SIMPLE",
    AUTO: "AUTO",
    RTL: "RTL",
    SMART_RTL: "SMART_RTL",
    GUIDED: "GUIDED",
    INITIALISING: "INITIALISING",
}
SIMULATED_MODES = frozenset({MANUAL, HOLD, RTL, GUIDED})
# Modes whose enter() needs a position estimate (Mode::requires_position()).
NEEDS_POSITION = frozenset({AUTO, RTL, SMART_RTL, GUIDED, LOITER, FOLLOW})

# Messages the autopilot streams at 1 Hz before anyone asks (SITL, per the note).
DEFAULT_STREAMS = (
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT,
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
)
# FENCE_STATUS streams only when asked (and, as GCS_MAVLINK::send_fence_status, only while
# the fence is enabled).
STREAMABLE = frozenset(
    {*DEFAULT_STREAMS, mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_FENCE_STATUS}
)


@dataclass(frozen=True)
class SimConfig:
    """Everything about the simulated rover; defaults follow ArduRover's where it has one."""

    # EKF origin (GPS_GLOBAL_ORIGIN); the default is ArduPilot SITL's CMAC field.
    origin_lat: float = -35.363261
    origin_lon: float = 149.165230
    origin_alt_m: float = 584.0
    # Start pose: true metres east/north of the origin, compass heading.
    start_east_m: float = 0.0
    start_north_m: float = 0.0
    start_heading_deg: float = 0.0
    sysid: int = 1
    compid: int = 1
    initial_mode: int = MANUAL
    armed: bool = False
    # WP_SPEED; velocity targets are capped at it too (get_speed_default()).
    wp_speed: float = 3.0
    # Measured on SITL: 2 m/s reached in ~2 s; 3 m/s -> 0 in ~2.5 s.
    accel_max: float = 1.0
    decel_max: float = 1.2
    # ATC_STR_RAT_MAX (a skid-steer SITL turns at ~0.8 rad/s flat out), ATC_STR_ANG_P,
    # TURN_MAX_G; skid steering shares the motors, steering first (see physics.py).
    turn_rate_max_dps: float = 46.0
    skid_steer: bool = True
    heading_p: float = 2.0
    turn_max_g: float = 0.6
    # WP_PIVOT_ANGLE / WP_PIVOT_RATE (skid steering pivots when far off the bearing), WP_RADIUS.
    pivot_angle_deg: float = 60.0
    pivot_rate_dps: float = 90.0
    wp_radius_m: float = 2.0
    # GUID_TIMEOUT (3 s, fixed on older firmware).
    guided_timeout_s: float = 3.0
    physics_hz: float = 50.0
    stream_hz: float = 1.0
    # Boot timeline of a fresh SITL start, multiplied by boot_scale (0.1 for quick tests).
    boot_scale: float = 0.1
    heartbeat_after_s: float = 1.0
    gps_fix_after_s: float = 10.0
    origin_after_s: float = 20.0
    prearm_after_s: float = 24.0
    # FS_GCS_ENABLE, FS_GCS_TIMEOUT, FS_TIMEOUT, FS_ACTION = HOLD; SYSID_MYGCS.
    fs_gcs_enable: bool = False
    fs_gcs_timeout_s: float = 5.0
    fs_timeout_s: float = 1.5
    gcs_sysid: int = 255
    # Fence items the autopilot's storage takes; a larger upload is refused (NO_SPACE).
    fence_max_items: int = 255

    def __post_init__(self) -> None:
        GeoFrame(self.origin_lat, self.origin_lon, self.origin_alt_m)
        for name in ("wp_speed", "accel_max", "decel_max", "turn_rate_max_dps", "physics_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.initial_mode not in SIMULATED_MODES:
            raise ValueError(f"initial_mode must be one of {sorted(SIMULATED_MODES)}")
        if not 1 <= self.sysid <= 255 or not 0 <= self.compid <= 255:
            raise ValueError("sysid must be 1..255 and compid 0..255")
        if not self.boot_scale >= 0:
            raise ValueError(f"boot_scale must be >= 0, got {self.boot_scale!r}")

    def limits(self) -> physics.Limits:
        """The body's limits from ArduRover's parameters (the simulator's and the replica's)."""
        return physics.Limits(
            speed_max=self.wp_speed,
            accel_max=self.accel_max,
            decel_max=self.decel_max,
            turn_rate_max=math.radians(self.turn_rate_max_dps),
            turn_max_g=self.turn_max_g,
            skid_steer=self.skid_steer,
        )


@dataclass(frozen=True)
class SimSnapshot:
    """What the simulator knows, for tests and the control port."""

    time_s: float
    mode: str
    armed: bool
    submode: str
    east_m: float
    north_m: float
    lat: float
    lon: float
    speed: float
    heading_deg: float
    yaw_rate: float
    has_fix: bool
    has_origin: bool
    prearm_ok: bool
    link_dropped: bool
    gcs_failsafe: bool
    # The position target being driven to (GUIDED WP or RTL), true metres E/N of the origin.
    wp_target: tuple[float, float] | None = None
    counters: dict[str, int] = field(default_factory=dict)
    intervals_us: dict[int, int] = field(default_factory=dict)


def mode_number(mode: int | str) -> int:
    if isinstance(mode, int):
        return mode
    text = mode.strip().upper()
    if text.isdigit():
        return int(text)
    for number, name in MODE_NAMES.items():
        if name == text:
            return number
    raise ValueError(f"unknown rover mode {mode!r}")
