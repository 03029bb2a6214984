"""MAVLink driver: one rover's ArduRover autopilot in GUIDED mode, through pymavlink.

Threads: the caller's control loop, and one I/O thread started by `start()` that owns the
socket. The I/O thread reads and parses everything, sends our HEARTBEAT, runs the command
(COMMAND_LONG + COMMAND_ACK) retries and the mode/arming steps; `read` and `send` only touch
state under a lock, so neither ever blocks on the link. Targets built by `send` are queued and
go out within one I/O turn (<= 10 ms).

Who drives (`VehicleState.commanding`, `human_override`):
- setup: after `start()`, `request_resume()`, or driving again after our own `stop()`, the
  driver may switch to GUIDED (if `allow_mode_change`) and arm (if `allow_arm`); it becomes
  active once the autopilot is in GUIDED, armed, and we have a fresh position.
- active: targets go out on every `send`. If the mode leaves GUIDED, or the vehicle is
  disarmed, without our asking (RC switch, a GCS, a failsafe), that is a human override.
- override: no targets, no mode changes, ever, until `request_resume()`; with
  resume_policy="auto" also when someone else puts it back in GUIDED (armed).
- stopped: after `stop()`: HOLD (or a zero-velocity target); a later non-stop `send` goes
  back to setup, since the HOLD was ours to undo.

Frames: see `swarmd.geodesy`. LOCAL_POSITION_NED is relative to the EKF origin and in
ArduPilot's own projection, so it is converted through WGS84, never added as an offset.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.geodesy import EkfOrigin, GeoFrame, wrap_pi
from swarmd.vehicle.base import DriverCounters, VehicleCommand, VehicleState
from swarmd.vehicle.mavlink_config import MavlinkConfig, parse_connection
from swarmd.workspace import Workspace

log = logging.getLogger(__name__)

# ArduRover custom modes (Rover/mode.h).
MODE_MANUAL, MODE_HOLD, MODE_AUTO, MODE_RTL, MODE_GUIDED = 0, 4, 10, 11, 15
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

# SET_POSITION_TARGET_LOCAL_NED type_mask values (set bits = ignore). ArduRover drops any
# target whose acceleration bits (0x1C0) are clear, with "Ignoring ...; set ACC_IGNORE in mask"
# (Rover GCS_Mavlink.cpp), so every mask here keeps them set.
MASK_VELOCITY = 0x0DC7  # velocity only: speed |(vx, vy)| capped at WP_SPEED, heading atan2(vy, vx)
MASK_VELOCITY_YAW = 0x09C7  # velocity + heading: stop without the atan2(0, 0) = North turn
MASK_VELOCITY_YAW_RATE = 0x05C7  # velocity + turn rate
MASK_POSITION = 0x0DF8  # position only; velocity and yaw in the message would be ignored
_ACC_IGNORE = 0x1C0

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

# Telemetry we ask for; origin is also streamed by default at 1 Hz, and never moves once set,
# so 1 Hz is all it needs.
_TELEMETRY = (
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE,
)
_ORIGIN_HZ = 1.0

# Heartbeats that are not an autopilot's.
_NOT_VEHICLE_TYPES = frozenset(
    {
        mavlink2.MAV_TYPE_GCS,
        mavlink2.MAV_TYPE_GIMBAL,
        mavlink2.MAV_TYPE_ADSB,
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink2.MAV_TYPE_CAMERA,
        mavlink2.MAV_TYPE_ANTENNA_TRACKER,
    }
)

_SETUP, _ACTIVE, _OVERRIDE, _STOPPED = "setup", "active", "override", "stopped"
# Between two attempts at the same setup step (mode change, arming) after one failed.
_SETUP_RETRY_S = 2.0
_IO_TICK_S = 0.01
_ZERO_SPEED = 0.05
_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}


def mode_name(mode: int | None) -> str:
    if mode is None:
        return "UNKNOWN"
    return ROVER_MODES.get(mode, f"MODE_{mode}")


# --- transports ---------------------------------------------------------------------------------


class _Transport:
    """Non-blocking bytes in and out; never raises on link trouble."""

    def fileno(self) -> int | None:
        raise NotImplementedError

    def recv(self) -> bytes:
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def service(self, now: float) -> None:
        """Housekeeping (reconnects, flushing) once per I/O turn."""

    def close(self) -> None:
        raise NotImplementedError


class _UdpTransport(_Transport):
    def __init__(self, host: str, port: int, listen: bool) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._listen = listen
        self._peer: tuple[str, int] | None = None
        if listen:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((host, port))
        else:
            self._peer = (socket.gethostbyname(host), port)

    def fileno(self) -> int | None:
        return self._sock.fileno()

    def recv(self) -> bytes:
        try:
            data, addr = self._sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            # ICMP port unreachable (the autopilot side is down) surfaces as ECONNREFUSED.
            return b""
        if self._listen:
            # udpin answers whoever spoke last, as pymavlink's udpin does.
            self._peer = addr
        return bytes(data)

    def send(self, data: bytes) -> None:
        if self._peer is None:
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(data, self._peer)

    def close(self) -> None:
        self._sock.close()


class _TcpTransport(_Transport):
    _RETRY_S = 1.0
    _BACKLOG = 64 * 1024

    def __init__(self, host: str, port: int) -> None:
        self._addr = (host, port)
        self._sock: socket.socket | None = None
        self._out = bytearray()
        self._next_try = 0.0
        self._closed = False

    def fileno(self) -> int | None:
        return self._sock.fileno() if self._sock is not None else None

    def service(self, now: float) -> None:
        if self._sock is None and not self._closed and now >= self._next_try:
            self._next_try = now + self._RETRY_S
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            # Short: a connect that hangs holds up only the I/O thread, and close() joins it.
            sock.settimeout(0.3)
            try:
                sock.connect(self._addr)
            except OSError:
                sock.close()
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self._out.clear()
            log.info("mavlink: TCP connected to %s:%d", *self._addr)
        self._flush()

    def _drop(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
            log.warning("mavlink: TCP connection to %s:%d lost", *self._addr)

    def recv(self) -> bytes:
        if self._sock is None:
            return b""
        try:
            data = self._sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._drop()
            return b""
        if not data:
            self._drop()
        return data

    def _flush(self) -> None:
        if self._sock is None or not self._out:
            return
        try:
            sent = self._sock.send(self._out)
            del self._out[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                self._drop()

    def send(self, data: bytes) -> None:
        if self._sock is None:
            return
        self._out += data
        if len(self._out) > self._BACKLOG:
            # Old targets are worse than none; keep the newest bytes only at a frame boundary.
            self._out = bytearray(data)
        self._flush()

    def close(self) -> None:
        self._closed = True
        self._drop()


class _SerialTransport(_Transport):
    """A serial device through pymavlink's mavserial (needs pyserial installed)."""

    def __init__(self, device: str, baud: int) -> None:
        from pymavlink import mavutil

        self._conn: Any = mavutil.mavlink_connection(device, baud=baud, autoreconnect=True)

    def fileno(self) -> int | None:
        fd = getattr(self._conn, "fd", None)
        return fd if isinstance(fd, int) else None

    def recv(self) -> bytes:
        try:
            data = self._conn.recv(4096)
        except Exception:  # pyserial raises its own types on unplug
            return b""
        return bytes(data) if data else b""

    def send(self, data: bytes) -> None:
        with contextlib.suppress(Exception):
            self._conn.write(data)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._conn.close()


def _open_transport(config: MavlinkConfig) -> _Transport:
    parsed = parse_connection(config.connection)
    if parsed is None:
        return _SerialTransport(config.connection, config.baud)
    kind, host, port = parsed
    if kind == "tcp":
        return _TcpTransport(host, port)
    return _UdpTransport(host, port, listen=kind == "udpin")


# --- commands -----------------------------------------------------------------------------------


@dataclass
class _Command:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    label: str
    on_result: Callable[[int | None], None] | None = None
    attempts: int = 0
    sent_at: float = 0.0


# --- the driver ---------------------------------------------------------------------------------


class MavlinkVehicle:
    """`swarmd.vehicle.base.Vehicle` for an ArduRover autopilot over MAVLink.

    `frame` and `workspace` come from `swarmd.geodesy.workspace_from_corners`: positions are
    reported, and targets are bounded, in the workspace's EN metres.
    """

    def __init__(self, config: MavlinkConfig, frame: GeoFrame, workspace: Workspace) -> None:
        self.config = config
        self.frame = frame
        self.workspace = workspace
        self.counters = DriverCounters()
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._heard = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._transport: _Transport | None = None
        self._t0 = time.monotonic()
        # Encoder (I/O thread only: it owns the sequence number) and parser.
        self._mav = mavlink2.MAVLink(
            None, srcSystem=config.source_system, srcComponent=config.source_component
        )
        self._parser = mavlink2.MAVLink(
            None, srcSystem=config.source_system, srcComponent=config.source_component
        )
        self._parser.robust_parsing = True

        # Everything below is guarded by _lock.
        self._target: tuple[int, int] | None = None
        self._last_rx: float | None = None
        self._link_up = False
        self._mode: int | None = None
        self._armed = False
        self._prearm_ok: bool | None = None
        self._origin: EkfOrigin | None = None
        self._boot_ms: int | None = None
        self._pos_en: tuple[float, float] | None = None
        self._vel_en = (0.0, 0.0)
        self._heading = 0.0
        self._pos_time: float | None = None
        self._local_time: float | None = None
        self._latlon: tuple[float, float] | None = None
        self._phase = _SETUP
        self._setup_saw_guided = False
        self._override_reason = ""
        self._mode_wanted: int | None = None  # a mode change of ours in flight
        self._arm_wanted = False
        self._last_mode_try = -math.inf
        self._last_arm_try = -math.inf
        self._queue: deque[_Command] = deque()
        self._inflight: dict[int, _Command] = {}
        self._outbox: deque[Any] = deque(maxlen=16)
        self._next_heartbeat = 0.0
        self._last_position_target: tuple[float, float] | None = None
        self._last_position_target_at = -math.inf
        self._note = "not started"
        self._texts: deque[str] = deque(maxlen=32)
        self._text_parts: dict[int, list[str]] = {}

    # --- Vehicle interface --------------------------------------------------------------------

    def start(self, now: float) -> None:
        """Open the link and wait for the autopilot, then (bounded) for GUIDED + armed + fix.

        Raises TimeoutError if no autopilot HEARTBEAT is heard within connect_timeout_s, and
        OSError if the connection cannot be opened (a port in use, a missing device).
        """
        if self._thread is not None:
            return
        self._closing.clear()
        self._transport = _open_transport(self.config)
        with self._lock:
            self._phase = _SETUP
            self._note = f"waiting for an autopilot on {self.config.connection}"
        self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
        self._thread.start()
        if not self._heard.wait(self.config.connect_timeout_s):
            self.close()
            raise TimeoutError(
                f"no autopilot HEARTBEAT on {self.config.connection} within "
                f"{self.config.connect_timeout_s:g} s"
            )
        if not self._ready.wait(self.config.ready_timeout_s):
            log.warning(
                "mavlink: not ready after %.0f s (%s); carrying on in the background",
                self.config.ready_timeout_s,
                self.read(now).detail,
            )

    def read(self, now: float) -> VehicleState:
        mono = time.monotonic()
        with self._lock:
            link = self._link_alive(mono)
            fresh = self._fresh(mono)
            age = mono - self._pos_time if self._pos_time is not None else 0.0
            lat, lon = self._latlon if self._latlon is not None else (None, None)
            return VehicleState(
                stamp=now - age,
                position_en=self._pos_en if self._pos_en is not None else (0.0, 0.0),
                velocity_en=self._vel_en if fresh else (0.0, 0.0),
                heading=self._heading,
                fresh=fresh,
                link=link,
                healthy=link and fresh,
                armed=self._armed,
                mode=mode_name(self._mode),
                commanding=self._commanding(mono),
                human_override=self._phase == _OVERRIDE,
                lat=lat,
                lon=lon,
                detail=self._detail(mono),
            )

    def send(self, command: VehicleCommand, now: float) -> None:
        mono = time.monotonic()
        with self._lock:
            try:
                self._send_locked(command, mono)
            except Exception:
                # The control loop must never see an exception from here.
                log.exception("mavlink: send failed")
                self.counters.count("send_error")

    def _send_locked(self, command: VehicleCommand, mono: float) -> None:
        if self._phase == _STOPPED and not command.stop:
            self._enter_setup("driving again after our stop")
        if self._phase != _ACTIVE or not self._link_alive(mono) or self._target is None:
            return
        if command.stop or not self._commanding(mono):
            # Asked to stop, or blind (stale position, or no EKF origin for a position
            # target): halt in place rather than coast on the last target.
            self._queue_zero_velocity()
            return
        if self.config.command_mode == "position":
            self._queue_position(command, mono)
        else:
            self._queue_velocity(command)

    def stop(self, now: float) -> None:
        with self._lock:
            if self._phase == _OVERRIDE:
                # A human has the vehicle; switching it to HOLD would take it from them.
                log.info("mavlink: stop() ignored under human override")
                return
            self._phase = _STOPPED
            self._ready.clear()
            if self._target is None:
                return
            if self.config.stop_action == "hold" and self.config.allow_mode_change:
                self._request_mode(MODE_HOLD, fallback_zero_velocity=True)
            else:
                self._queue_zero_velocity()

    def close(self) -> None:
        self._closing.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
            if self._thread.is_alive():
                log.warning("mavlink: I/O thread did not stop within 1 s")
        self._thread = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def request_resume(self, now: float) -> None:
        with self._lock:
            if self._phase in (_OVERRIDE, _STOPPED):
                log.info("mavlink: operator resume requested (%s)", self._phase)
            self._enter_setup("operator resume")

    def statustexts(self) -> list[str]:
        """The autopilot's latest STATUSTEXTs (oldest first), also logged as they come."""
        with self._lock:
            return list(self._texts)

    # --- state helpers (lock held) ------------------------------------------------------------

    def _link_alive(self, mono: float) -> bool:
        return self._last_rx is not None and mono - self._last_rx < self.config.link_timeout_s

    def _fresh(self, mono: float) -> bool:
        return self._pos_time is not None and mono - self._pos_time < self.config.link_timeout_s

    def _commanding(self, mono: float) -> bool:
        if self._phase != _ACTIVE or not self._link_alive(mono) or not self._fresh(mono):
            return False
        return self.config.command_mode == "velocity" or self._origin is not None

    def _detail(self, mono: float) -> str:
        if self._last_rx is None:
            return self._note
        if not self._link_alive(mono):
            return f"link lost {mono - self._last_rx:.1f} s ago"
        if self._phase == _OVERRIDE:
            return f"human override: {self._override_reason}"
        if self._phase == _STOPPED:
            return f"stopped ({self.config.stop_action})"
        if not self._fresh(mono):
            return "no fresh position"
        return self._note

    def _enter_setup(self, why: str) -> None:
        self._phase = _SETUP
        self._override_reason = ""
        self._setup_saw_guided = self._mode == MODE_GUIDED
        self._last_mode_try = self._last_arm_try = -math.inf
        self._last_position_target = None
        self._note = why

    def _override(self, reason: str) -> None:
        if self._phase == _OVERRIDE:
            return
        log.warning("mavlink: human override (%s): no more targets until resumed", reason)
        self.counters.count("human_override")
        self._phase = _OVERRIDE
        self._override_reason = reason
        self._ready.clear()
        self._mode_wanted = None
        # Our own mode/arm requests still queued or being retried must not land after the
        # human took over.
        mine = (mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM)
        self._queue = deque(c for c in self._queue if c.command not in mine)
        for cmd_id in mine:
            self._inflight.pop(cmd_id, None)
        self._arm_wanted = False

    def _position_usable(self, mono: float) -> bool:
        return self._fresh(mono) and (
            self.config.command_mode == "velocity" or self._origin is not None
        )

    # --- targets (lock held) ------------------------------------------------------------------

    def _target_msg(
        self,
        mask: int,
        frame: int,
        pos: tuple[float, float] = (0.0, 0.0),
        vel: tuple[float, float] = (0.0, 0.0),
        yaw: float = 0.0,
        yaw_rate: float = 0.0,
    ) -> Any:
        assert self._target is not None
        boot_ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        return mavlink2.MAVLink_set_position_target_local_ned_message(
            boot_ms,
            self._target[0],
            self._target[1],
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

    def _here(self) -> tuple[float, float]:
        if self._latlon is not None:
            return self._latlon
        return (self.frame.lat, self.frame.lon)

    def _queue_zero_velocity(self) -> None:
        # Velocity (0, 0) alone would mean heading atan2(0, 0) = North, which a skid-steer
        # rover turns to on the spot; giving the current heading holds it.
        lat, lon = self._here()
        compass = math.radians(self.frame.compass_from_yaw(lat, lon, self._heading))
        self._outbox.append(
            self._target_msg(MASK_VELOCITY_YAW, MAV_FRAME_LOCAL_NED, yaw=wrap_pi(compass))
        )
        self._last_position_target = None

    def _cut_to_workspace(self, v: tuple[float, float]) -> tuple[float, float]:
        """Cut each velocity component that would cross the workspace edge within the horizon."""
        assert self._pos_en is not None
        h = self.config.boundary_horizon_s
        out = []
        for value, x, size in (
            (v[0], self._pos_en[0], self.workspace.width),
            (v[1], self._pos_en[1], self.workspace.height),
        ):
            if value < 0.0:
                value = max(value, min(0.0, -x / h))
            elif value > 0.0:
                value = min(value, max(0.0, (size - x) / h))
            out.append(value)
        return out[0], out[1]

    def _queue_velocity(self, command: VehicleCommand) -> None:
        ve, vn = command.velocity_en
        if not (math.isfinite(ve) and math.isfinite(vn)):
            self.counters.count("bad_command")
            self._queue_zero_velocity()
            return
        ve, vn = self._cut_to_workspace((ve, vn))
        lat, lon = self._here()
        if command.yaw_rate is not None and math.isfinite(command.yaw_rate):
            # Turn rate + speed: ArduRover takes the speed's sign from vx, so say it in the
            # body frame, vx forward. Yaw rate is clockwise in NED, CCW in ours.
            forward = ve * math.cos(self._heading) + vn * math.sin(self._heading)
            self._outbox.append(
                self._target_msg(
                    MASK_VELOCITY_YAW_RATE,
                    MAV_FRAME_BODY_NED,
                    vel=(forward, 0.0),
                    yaw_rate=-command.yaw_rate,
                )
            )
            return
        if math.hypot(ve, vn) < _ZERO_SPEED:
            self._queue_zero_velocity()
            return
        v_north, v_east = self.frame.en_to_local_ne(lat, lon, ve, vn)
        self._outbox.append(
            self._target_msg(MASK_VELOCITY, MAV_FRAME_LOCAL_NED, vel=(v_north, v_east))
        )

    def _queue_position(self, command: VehicleCommand, mono: float) -> None:
        assert self._pos_en is not None and self._origin is not None
        if command.path_en:
            k = max(0, math.ceil(self.config.position_lookahead_s / self.config.path_step_s) - 1)
            point = command.path_en[min(k, len(command.path_en) - 1)]
        else:
            t = self.config.position_lookahead_s
            point = (
                self._pos_en[0] + command.velocity_en[0] * t,
                self._pos_en[1] + command.velocity_en[1] * t,
            )
        if not (math.isfinite(point[0]) and math.isfinite(point[1])):
            self.counters.count("bad_command")
            return
        point = (
            min(max(point[0], 0.0), self.workspace.width),
            min(max(point[1], 0.0), self.workspace.height),
        )
        last = self._last_position_target
        if (
            last is not None
            and math.dist(last, point) <= self.config.position_resend_m
            and mono - self._last_position_target_at < self.config.position_refresh_s
        ):
            return
        north, east = self.frame.ekf_ned_from_en(self._origin, *point)
        self._outbox.append(self._target_msg(MASK_POSITION, MAV_FRAME_LOCAL_NED, pos=(north, east)))
        self._last_position_target = point
        self._last_position_target_at = mono

    # --- commands (lock held) -----------------------------------------------------------------

    def _queue_command(
        self,
        command: int,
        params: tuple[float, ...],
        label: str,
        on_result: Callable[[int | None], None] | None = None,
    ) -> None:
        p = (tuple(params) + (0.0,) * 7)[:7]
        self._queue.append(_Command(command, p, label, on_result))  # type: ignore[arg-type]

    def _request_intervals(self) -> None:
        for msgid in _TELEMETRY:
            self._queue_command(
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                (msgid, 1e6 / self.config.telemetry_hz),
                f"interval {msgid} at {self.config.telemetry_hz:g} Hz",
            )
        self._queue_command(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            (mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1e6 / _ORIGIN_HZ),
            "interval GPS_GLOBAL_ORIGIN",
        )

    def _request_mode(self, mode: int, fallback_zero_velocity: bool = False) -> None:
        self._mode_wanted = mode
        self._last_mode_try = time.monotonic()

        def done(result: int | None) -> None:
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                # ArduPilot ACKs DO_SET_MODE only after set_mode() succeeded, and a HEARTBEAT
                # sent after the ACK carries the new mode: no need to wait up to 1 s for it.
                self._observe(mode, None)
            else:
                if self._mode_wanted == mode:
                    self._mode_wanted = None
                if fallback_zero_velocity and self._phase == _STOPPED and self._target:
                    log.warning("mavlink: HOLD refused; stopping with a zero-velocity target")
                    self._queue_zero_velocity()

        # MAV_CMD_DO_SET_MODE: param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the custom mode.
        self._queue_command(
            mavlink2.MAV_CMD_DO_SET_MODE,
            (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
            f"mode {mode_name(mode)}",
            done,
        )

    def _request_arm(self) -> None:
        self._arm_wanted = True
        self._last_arm_try = time.monotonic()

        def done(result: int | None) -> None:
            self._arm_wanted = False
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                self._observe(None, True)

        # param1 1 = arm; param2 stays 0: never force (21196) past the pre-arm checks.
        self._queue_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0), "arm", done)

    def _pump_commands(self, mono: float) -> list[Any]:
        """Commands to (re)send now: one in flight per command id, since ACKs name only that."""
        out: list[Any] = []
        for cmd_id, cmd in list(self._inflight.items()):
            if mono - cmd.sent_at < self.config.command_timeout_s:
                continue
            if cmd.attempts >= self.config.command_attempts:
                del self._inflight[cmd_id]
                log.warning("mavlink: %s: no COMMAND_ACK after %d tries", cmd.label, cmd.attempts)
                self.counters.count("command_timeout")
                if cmd.on_result is not None:
                    cmd.on_result(None)
            elif self._link_alive(mono):
                out.append(self._command_msg(cmd, mono))
        waiting: deque[_Command] = deque()
        while self._queue:
            cmd = self._queue.popleft()
            if cmd.command in self._inflight:
                waiting.append(cmd)
                continue
            self._inflight[cmd.command] = cmd
            out.append(self._command_msg(cmd, mono))
        self._queue = waiting
        return out

    def _command_msg(self, cmd: _Command, mono: float) -> Any:
        assert self._target is not None
        # confirmation counts retransmissions (MAVLink command protocol).
        confirmation = cmd.attempts
        cmd.attempts += 1
        cmd.sent_at = mono
        return mavlink2.MAVLink_command_long_message(
            self._target[0], self._target[1], cmd.command, confirmation, *cmd.params
        )

    def _on_ack(self, msg: Any) -> None:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.config.source_system):
            self.counters.count("ack_for_other")
            return
        cmd = self._inflight.get(int(msg.command))
        if cmd is None:
            return
        result = int(msg.result)
        if result == mavlink2.MAV_RESULT_IN_PROGRESS:
            cmd.sent_at = time.monotonic()
            return
        if result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED and (
            cmd.attempts < self.config.command_attempts
        ):
            cmd.sent_at = time.monotonic() - self.config.command_timeout_s + 0.2
            return
        del self._inflight[cmd.command]
        name = _RESULT_NAMES.get(result, str(result))
        if result == mavlink2.MAV_RESULT_ACCEPTED:
            log.debug("mavlink: %s accepted", cmd.label)
        else:
            log.warning("mavlink: %s refused: %s", cmd.label, name)
            self.counters.count("command_refused")
        if cmd.on_result is not None:
            cmd.on_result(result)

    # --- I/O thread ---------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._closing.is_set():
            try:
                self._io_turn()
            except Exception:
                # The link must outlive any one bad message or bug in a handler.
                log.exception("mavlink: I/O turn failed")
                with self._lock:
                    self.counters.count("io_error")
                time.sleep(0.05)

    def _io_turn(self) -> None:
        transport = self._transport
        if transport is None:
            return
        mono = time.monotonic()
        transport.service(mono)
        fd = transport.fileno()
        if fd is not None:
            try:
                select.select([fd], [], [], _IO_TICK_S)
            except (OSError, ValueError):
                time.sleep(_IO_TICK_S)
        else:
            time.sleep(_IO_TICK_S)
        for _ in range(256):
            data = transport.recv()
            if not data:
                break
            try:
                msgs = self._parser.parse_buffer(data) or []
            except Exception:
                msgs = []
                with self._lock:
                    self.counters.count("bad_data")
            with self._lock:
                for msg in msgs:
                    self._handle(msg, time.monotonic())
        mono = time.monotonic()
        with self._lock:
            out = self._tick(mono)
            out.extend(self._outbox)
            self._outbox.clear()
        for msg in out:
            buf = bytes(msg.pack(self._mav))
            self._mav.seq = (self._mav.seq + 1) % 256
            transport.send(buf)

    def _heartbeat_msg(self) -> Any:
        kind = (
            mavlink2.MAV_TYPE_GCS
            if self.config.heartbeat_type == "gcs"
            else mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
        )
        return mavlink2.MAVLink_heartbeat_message(
            kind, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
        )

    def _tick(self, mono: float) -> list[Any]:
        """Periodic work (lock held): heartbeat, link watch, setup steps, command retries."""
        out: list[Any] = []
        if mono >= self._next_heartbeat:
            out.append(self._heartbeat_msg())
            self._next_heartbeat = mono + 1.0 / self.config.heartbeat_hz
        if self._link_up and not self._link_alive(mono):
            self._link_up = False
            self.counters.count("link_lost")
            log.warning(
                "mavlink: link lost (nothing from the autopilot for %.1f s)",
                self.config.link_timeout_s,
            )
        if self._target is None:
            return out
        if self._link_up:
            self._setup_step(mono)
        out.extend(self._pump_commands(mono))
        return out

    def _setup_step(self, mono: float) -> None:
        if (
            self._phase == _OVERRIDE
            and self.config.resume_policy == "auto"
            and self._mode == MODE_GUIDED
            and self._armed
        ):
            log.info("mavlink: someone put the vehicle back in GUIDED; resuming (auto)")
            self._phase = _ACTIVE
            self._override_reason = ""
            self._last_position_target = None
        if self._phase != _SETUP:
            if self._phase == _ACTIVE and self._commanding(mono):
                self._ready.set()
            return
        if self._mode_wanted is not None and mono - self._last_mode_try > 3.0:
            # Accepted but never seen in a HEARTBEAT (or lost): let the step run again.
            self._mode_wanted = None
        if not self._position_usable(mono):
            self._note = (
                "waiting for the EKF origin"
                if self._pos_time is not None
                else "waiting for a position"
            )
            return
        if self._mode != MODE_GUIDED:
            if not self.config.allow_mode_change:
                self._note = "waiting for someone to select GUIDED"
            elif self._mode_wanted is None and mono - self._last_mode_try >= _SETUP_RETRY_S:
                log.info("mavlink: switching %s -> GUIDED", mode_name(self._mode))
                self._request_mode(MODE_GUIDED)
                self._note = "switching to GUIDED"
            return
        if not self._armed:
            if not self.config.allow_arm:
                self._note = "waiting for someone to arm"
            elif self._prearm_ok is False:
                self._note = "waiting for the pre-arm checks"
            elif not self._arm_wanted and mono - self._last_arm_try >= _SETUP_RETRY_S:
                log.info("mavlink: arming")
                self._request_arm()
                self._note = "arming"
            return
        self._phase = _ACTIVE
        self._note = "commanding"
        self._last_position_target = None
        log.info("mavlink: GUIDED and armed; commanding")
        if self._commanding(mono):
            self._ready.set()

    # --- incoming (lock held) -----------------------------------------------------------------

    def _handle(self, msg: Any, mono: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self.counters.count("bad_crc" if "CRC" in reason else "bad_data")
            return
        if kind.startswith("UNKNOWN"):
            self.counters.count("unknown_message")
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.config.source_system, self.config.source_component):
            self.counters.count("own_echo")
            return
        if self._target is None:
            if kind == "HEARTBEAT" and self._is_autopilot(msg, src):
                self._target = src
                log.info(
                    "mavlink: autopilot sysid %d compid %d (type %d, autopilot %d)",
                    src[0],
                    src[1],
                    msg.type,
                    msg.autopilot,
                )
            else:
                self.counters.count("before_autopilot")
                return
        if src[0] != self._target[0]:
            self.counters.count("other_system")
            return
        if src[1] != self._target[1]:
            self.counters.count("other_component")
            return
        if not self._link_up:
            self._link_up = True
            if self._last_rx is not None:
                log.info("mavlink: link back after %.1f s", mono - self._last_rx)
            # Rates last until the autopilot restarts, but it may have restarted meanwhile.
            self._request_intervals()
        self._last_rx = mono
        handler = self._HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg, mono)

    def _is_autopilot(self, msg: Any, src: tuple[int, int]) -> bool:
        if self.config.target_system is not None and src[0] != self.config.target_system:
            return False
        if src[1] == mavlink2.MAV_COMP_ID_GIMBAL:
            return False
        return (
            msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID and msg.type not in _NOT_VEHICLE_TYPES
        )

    def _on_heartbeat(self, msg: Any, mono: float) -> None:
        if msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            self.counters.count("other_component")
            return
        self._heard.set()
        self._observe(
            int(msg.custom_mode), bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        )

    def _observe(self, mode: int | None, armed: bool | None) -> None:
        """A new view of the mode and arming state, from a HEARTBEAT or an accepted command."""
        if mode is not None and mode != self._mode:
            old = self._mode
            self._mode = mode
            if old is not None:
                log.info("mavlink: mode %s -> %s", mode_name(old), mode_name(mode))
                self._on_mode_change(old, mode)
        if armed is not None and armed != self._armed:
            self._armed = armed
            if not armed and self._phase == _ACTIVE:
                self._override("disarmed by someone else")
        if self._mode == MODE_GUIDED and self._phase == _SETUP:
            self._setup_saw_guided = True

    def _on_mode_change(self, old: int, new: int) -> None:
        ours = self._mode_wanted == new
        if ours:
            self._mode_wanted = None
        if self._phase == _ACTIVE and new != MODE_GUIDED:
            self._override(f"mode changed to {mode_name(new)}")
        elif self._phase == _SETUP and self._setup_saw_guided and new != MODE_GUIDED and not ours:
            self._override(f"mode changed to {mode_name(new)} during setup")
        elif self._phase == _STOPPED and new not in (MODE_HOLD, MODE_GUIDED) and not ours:
            self._override(f"mode changed to {mode_name(new)} while stopped")

    def _on_sys_status(self, msg: Any, mono: float) -> None:
        bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        if msg.onboard_control_sensors_present & bit:
            self._prearm_ok = bool(msg.onboard_control_sensors_health & bit)

    def _on_origin(self, msg: Any, mono: float) -> None:
        try:
            origin = EkfOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        except ValueError:
            self.counters.count("invalid_origin")
            return
        if self._origin != origin:
            if self._origin is not None:
                log.warning(
                    "mavlink: EKF origin moved from %s to %s (autopilot restart?)",
                    self._origin,
                    origin,
                )
            else:
                log.info("mavlink: EKF origin %s", origin)
            self._origin = origin

    def _check_boot(self, time_boot_ms: int) -> None:
        """Notice an autopilot restart (its clock went back): forget the origin, ask again."""
        if self._boot_ms is not None and time_boot_ms + 5000 < self._boot_ms:
            log.warning("mavlink: autopilot restarted (time_boot_ms went back)")
            self._origin = None
            self._local_time = None
            self._request_intervals()
        self._boot_ms = time_boot_ms

    def _set_position(
        self, lat: float, lon: float, v_north: float, v_east: float, mono: float
    ) -> None:
        self._pos_en = self.frame.to_en(lat, lon)
        self._vel_en = self.frame.local_ne_to_en(lat, lon, v_north, v_east)
        self._latlon = (lat, lon)
        self._pos_time = mono

    def _on_global_position(self, msg: Any, mono: float) -> None:
        self._check_boot(int(msg.time_boot_ms))
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        if msg.lat == 0 and msg.lon == 0:
            # ArduPilot's way of saying it has no position yet.
            self.counters.count("no_position")
            return
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.counters.count("invalid_position")
            return
        if msg.hdg != 65535:
            self._heading = self.frame.yaw_from_compass(lat, lon, msg.hdg / 100.0)
        if self._local_time is not None and mono - self._local_time < (
            2.5 / self.config.telemetry_hz
        ):
            # LOCAL_POSITION_NED is the primary source while it flows and the origin is known.
            return
        self._set_position(lat, lon, msg.vx / 100.0, msg.vy / 100.0, mono)

    def _on_local_position(self, msg: Any, mono: float) -> None:
        values = (msg.x, msg.y, msg.vx, msg.vy)
        if not all(math.isfinite(v) for v in values):
            self.counters.count("nan_field")
            return
        self._check_boot(int(msg.time_boot_ms))
        if self._origin is None:
            self.counters.count("local_before_origin")
            return
        try:
            lat, lon = self._origin.wgs84_from_ned(float(msg.x), float(msg.y))
        except ValueError:
            self.counters.count("invalid_position")
            return
        self._set_position(lat, lon, float(msg.vx), float(msg.vy), mono)
        self._local_time = mono

    def _on_attitude(self, msg: Any, mono: float) -> None:
        if not math.isfinite(msg.yaw):
            self.counters.count("nan_field")
            return
        lat, lon = self._here()
        self._heading = self.frame.yaw_from_compass(lat, lon, math.degrees(msg.yaw))

    def _on_statustext(self, msg: Any, mono: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        text = text.rstrip("\x00")
        chunk_id = int(getattr(msg, "id", 0) or 0)
        if chunk_id:
            # MAVLink2 splits long texts into 50-byte chunks sharing an id; a short chunk ends it.
            parts = self._text_parts.setdefault(chunk_id, [])
            parts.append(text)
            if len(text.encode()) >= 50:
                if len(self._text_parts) > 8:
                    self._text_parts.pop(next(iter(self._text_parts)))
                return
            text = "".join(self._text_parts.pop(chunk_id))
        severity = int(msg.severity)
        if severity <= mavlink2.MAV_SEVERITY_ERROR:
            level = logging.ERROR
        elif severity <= mavlink2.MAV_SEVERITY_WARNING:
            level = logging.WARNING
        else:
            level = logging.INFO
        log.log(level, "autopilot: %s", text)
        self._texts.append(text)

    def _on_ack_msg(self, msg: Any, mono: float) -> None:
        self._on_ack(msg)

    def _on_reached(self, msg: Any, mono: float) -> None:
        log.debug("mavlink: position target reached")

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkVehicle, Any, float], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "SYS_STATUS": _on_sys_status,
        "GPS_GLOBAL_ORIGIN": _on_origin,
        "GLOBAL_POSITION_INT": _on_global_position,
        "LOCAL_POSITION_NED": _on_local_position,
        "ATTITUDE": _on_attitude,
        "STATUSTEXT": _on_statustext,
        "COMMAND_ACK": _on_ack_msg,
        "MISSION_ITEM_REACHED": _on_reached,
    }
