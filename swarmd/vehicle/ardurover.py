"""ArduRover's numbers: modes, type masks, command ids, timeouts, parameter names.

Sources: ArduPilot's Rover sources (Rover/mode.h, GCS_Mavlink.cpp, mode_guided.cpp) and what a
real ArduRover SITL showed (shared/notes/ardurover.md). Nothing here does anything.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

# Custom modes (Rover/mode.h Mode::Number).
MODE_MANUAL, MODE_HOLD, MODE_AUTO, MODE_RTL, MODE_GUIDED = 0, 4, 10, 11, 15
MODE_INITIALISING = 16
ROVER_MODES = {
    0: "MANUAL",
    1: "ACRO",
    3: "STEERING",
    4: "HOLD",
    5: "LOITER",
    6: "FOLLOW",
    7: "SIMPLE",
    8: "DOCK",
    9: "CIRCLE",
    10: "AUTO",
    11: "RTL",
    12: "SMART_RTL",
    15: "GUIDED",
    16: "INITIALISING",
}


def mode_name(mode: int | None) -> str:
    """ArduRover's name of a custom mode number ("UNKNOWN" for None)."""
    if mode is None:
        return "UNKNOWN"
    return ROVER_MODES.get(mode, f"MODE_{mode}")


# SET_POSITION_TARGET_LOCAL_NED type_mask values (set bits = ignore). ArduRover drops any
# target whose acceleration bits (0x1C0) are clear, with "Ignoring ...; set ACC_IGNORE in mask"
# (Rover GCS_Mavlink.cpp), so every mask here keeps them set.
MASK_VELOCITY = 0x0DC7  # velocity only: speed |(vx, vy)| capped at WP_SPEED, heading atan2(vy, vx)
MASK_VELOCITY_YAW = 0x09C7  # velocity + heading: stop without the atan2(0, 0) = North turn
MASK_VELOCITY_YAW_RATE = 0x05C7  # velocity + turn rate
MASK_POSITION = 0x0DF8  # position only; velocity and yaw in the message would be ignored
ACC_IGNORE = 0x1C0

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

# Command ids (MAV_CMD).
CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE  # 176
CMD_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM  # 400
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_FENCE_VERTEX_INCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # 5001
CMD_FENCE_VERTEX_EXCLUSION = mavlink2.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION  # 5002
ARM_FORCE_MAGIC = 21196  # param2 of ARM_DISARM that skips the pre-arm checks: never sent

RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}

# Velocity, heading and turn-rate targets time out this long after the last one ("target not
# received last 3secs, stopping"; GUID_TIMEOUT on newer firmware). Position targets never do.
GUIDED_TIMEOUT_S = 3.0

# Parameters, newest name first: newer firmware renamed SR0_* to MAV1_*, SYSID_THISMAV to
# MAV_SYSID, SYSID_MYGCS to MAV_GCS_SYSID; real rovers often run the older names.
PARAM_SYSID = ("MAV_SYSID", "SYSID_THISMAV")
PARAM_GCS_SYSID = ("MAV_GCS_SYSID", "SYSID_MYGCS")
# The vehicle model's sources ([vehicle] config): max turn rate (deg/s), max acceleration and
# deceleration (m/s/s), default speed in GUIDED/AUTO (m/s), cruise speed (m/s).
PARAM_TURN_RATE_MAX = "ATC_STR_RAT_MAX"
PARAM_ACCEL_MAX = "ATC_ACCEL_MAX"
PARAM_DECEL_MAX = "ATC_DECEL_MAX"
PARAM_WP_SPEED = "WP_SPEED"
PARAM_CRUISE_SPEED = "CRUISE_SPEED"
PARAM_FENCE_ENABLE = "FENCE_ENABLE"
PARAM_FENCE_TYPE = "FENCE_TYPE"  # bitmask: 4 = polygon
PARAM_FENCE_ACTION = "FENCE_ACTION"  # Rover: 0 report only, 1 RTL, 2 HOLD
FENCE_TYPE_POLYGON = 4
FENCE_ACTION_HOLD = 2

# Telemetry we ask for (MAV_CMD_SET_MESSAGE_INTERVAL; the rate lasts until the autopilot
# restarts); the origin is streamed at 1 Hz and never moves once set.
TELEMETRY = (
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,
)
ORIGIN_MSG_ID = mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
FENCE_STATUS_MSG_ID = mavlink2.MAVLINK_MSG_ID_FENCE_STATUS
ORIGIN_HZ = 1.0

# Heartbeats that are not an autopilot's.
NOT_VEHICLE_TYPES = frozenset(
    {
        mavlink2.MAV_TYPE_GCS,
        mavlink2.MAV_TYPE_GIMBAL,
        mavlink2.MAV_TYPE_ADSB,
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_TYPE_CAMERA,
        mavlink2.MAV_TYPE_ANTENNA_TRACKER,
    }
)

# A time_boot_ms this far behind the last one is a restart, not reordering (telemetry comes
# at 5 Hz: messages never arrive half a second out of order).
REBOOT_BACKSTEP_MS = 500
