"""The simulated autopilot's telemetry: the messages it streams, built from its truth.

Mixed into `RoverSimulator`; SITL's choices where it has one (the note): 0, 0 before the EKF
has a position, LOCAL_POSITION_NED only once there is an origin, and so on.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmd.geodesy import EkfOrigin, GeoFrame, wrap_pi

GUIDED, AUTO, RTL, SMART_RTL, MANUAL = 15, 10, 11, 12, 0

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)


def _i32(value: float) -> int:
    return max(-(2**31), min(2**31 - 1, round(value)))


class Telemetry:
    """Mixin: the attributes below belong to `RoverSimulator`."""

    config: Any
    _mav: Any
    _frame: GeoFrame
    _origin: EkfOrigin
    _boot: float
    _mode: int
    _armed: bool
    _e: float
    _n: float
    _psi: float
    _v: float
    _r: float
    fence: Any
    _fence_breached: bool
    _fence_breaches: int
    _fence_breach_ms: int

    def _send(self, msg: Any) -> None: ...
    def _has_fix(self, now: float) -> bool:
        raise NotImplementedError

    def _has_origin(self, now: float) -> bool:
        raise NotImplementedError

    def _prearm_ok(self, now: float) -> bool:
        raise NotImplementedError

    def _emit(self, msgid: int, now: float) -> None:
        c = self.config
        t_ms = int((now - self._boot) * 1000) & 0xFFFFFFFF
        fix, origin = self._has_fix(now), self._has_origin(now)
        lat, lon = self._frame.to_wgs84(self._e, self._n)
        vn, ve = self._v * math.cos(self._psi), self._v * math.sin(self._psi)
        if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self._armed:
                base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
            if self._mode in (GUIDED, AUTO, RTL, SMART_RTL):
                base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
            if self._mode == MANUAL:
                base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            state = mav.MAV_STATE_ACTIVE if self._armed else mav.MAV_STATE_STANDBY
            if not origin:
                state = mav.MAV_STATE_BOOT if not fix else mav.MAV_STATE_STANDBY
            self._send(
                self._mav.heartbeat_encode(
                    mav.MAV_TYPE_GROUND_ROVER,
                    mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base,
                    self._mode,
                    state,
                )
            )
        elif msgid == mav.MAVLINK_MSG_ID_FENCE_STATUS:
            if self.fence.enabled:
                breached = self._fence_breached
                self._send(
                    self._mav.fence_status_encode(
                        int(breached),
                        self._fence_breaches & 0xFFFF,
                        mav.FENCE_BREACH_BOUNDARY if breached else mav.FENCE_BREACH_NONE,
                        self._fence_breach_ms,
                    )
                )
        elif msgid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            health = _SENSORS & ~(
                mav.MAV_SYS_STATUS_SENSOR_GPS
                | mav.MAV_SYS_STATUS_AHRS
                | mav.MAV_SYS_STATUS_PREARM_CHECK
            )
            if fix:
                health |= mav.MAV_SYS_STATUS_SENSOR_GPS
            if origin:
                health |= mav.MAV_SYS_STATUS_AHRS
            if self._prearm_ok(now):
                health |= mav.MAV_SYS_STATUS_PREARM_CHECK
            self._send(
                self._mav.sys_status_encode(
                    _SENSORS, _SENSORS, health, 150, 12600, 150, 90, 0, 0, 0, 0, 0, 0
                )
            )
        elif msgid == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            self._send(
                self._mav.gps_raw_int_encode(
                    int((now - self._boot) * 1e6),
                    3 if fix else 1,
                    _i32(lat * 1e7) if fix else 0,
                    _i32(lon * 1e7) if fix else 0,
                    int(c.origin_alt_m * 1000),
                    121,
                    200,
                    int(abs(self._v) * 100),
                    int(math.degrees(self._psi) % 360.0 * 100) % 36000,
                    10 if fix else 0,
                )
            )
        elif msgid == mav.MAVLINK_MSG_ID_ATTITUDE:
            self._send(
                self._mav.attitude_encode(t_ms, 0.0, 0.0, wrap_pi(self._psi), 0.0, 0.0, self._r)
            )
        elif msgid == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            # Before the EKF has a position ArduPilot reports 0, 0 (the "no position" idiom).
            ok = fix and origin
            self._send(
                self._mav.global_position_int_encode(
                    t_ms,
                    _i32(lat * 1e7) if ok else 0,
                    _i32(lon * 1e7) if ok else 0,
                    int(c.origin_alt_m * 1000),
                    0,
                    round(vn * 100),
                    round(ve * 100),
                    0,
                    round(math.degrees(self._psi) % 360.0 * 100) % 36000,
                )
            )
        elif msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            if origin:
                north, east = self._origin.ned_from_wgs84(lat, lon)
                self._send(self._mav.local_position_ned_encode(t_ms, north, east, 0.0, vn, ve, 0.0))
        elif msgid == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN and origin:
            self._send(
                self._mav.gps_global_origin_encode(
                    _i32(c.origin_lat * 1e7),
                    _i32(c.origin_lon * 1e7),
                    int(c.origin_alt_m * 1000),
                    int((now - self._boot) * 1e6),
                )
            )
