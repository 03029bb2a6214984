"""A MAVLink rover that behaves like ArduRover in the GUIDED subset the swarm uses.

By concept: this module is the autopilot (modes, arming, commands, failsafe, the loop and
side channel); `guided` its GUIDED target rules, `physics` the body (skid steer, limits),
`telemetry` what it streams, `config` its settings and mode numbers, `fence` the geofence,
`links` the sockets.

The rules it copies come from shared/notes/ardurover.md (ArduPilot's docs plus a real
ArduRover SITL) and from ArduPilot's Rover sources (GCS_Mavlink.cpp, mode_guided.cpp,
failsafe.cpp, AP_Common/Location.cpp); each is cited where it is used. The dynamics are a
kinematic skid-steer model with ArduRover's default limits, not ArduRover's controllers.

Truth is kept in true metres on the tangent plane at the configured EKF origin; the autopilot's
LOCAL_POSITION_NED is derived from the truth's lat/lon with ArduPilot's own projection (see
`swarmd.geodesy.EkfOrigin`), as the real EKF does, so a driver that treats it as true metres is
caught out the same way it would be in the field.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmd.geodesy import EkfOrigin, GeoFrame
from tools.mavsim import physics
from tools.mavsim.config import (
    DEFAULT_STREAMS,
    GUIDED,
    HOLD,
    INITIALISING,
    MODE_NAMES,
    NEEDS_POSITION,
    RTL,
    SIMULATED_MODES,
    STREAMABLE,
    SimConfig,
    SimSnapshot,
    mode_number,
)
from tools.mavsim.control_port import ControlPort
from tools.mavsim.fence import SimFence
from tools.mavsim.guided import GuidedRules
from tools.mavsim.links import Endpoint, SerialPty, UdpListen, open_endpoints, parse_hostport
from tools.mavsim.physics import Body
from tools.mavsim.telemetry import Telemetry

log = logging.getLogger("mavsim")


class RoverSimulator(GuidedRules, Telemetry, ControlPort):
    """The simulated autopilot, in its own thread. Use as a context manager or start()/stop().

    Endpoints are `(host, port)` pairs; with none given it listens on UDP 127.0.0.1 on a free
    port (see `udp_port` / `connection`). The side channel for tests: `set_mode_from_rc`,
    `set_armed_from_rc`, `drop_link`, `mute_acks`, `inject_raw`, `inject_message`, `snapshot`,
    `statustexts`.
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        *,
        udp_listen: Sequence[tuple[str, int] | str] = (),
        udp_out: Sequence[tuple[str, int] | str] = (),
        tcp_listen: Sequence[tuple[str, int] | str] = (),
        serial_pty: bool = False,
    ) -> None:
        self.config = config or SimConfig()
        c = self.config

        def addrs(items: Sequence[tuple[str, int] | str]) -> list[tuple[str, int]]:
            return [parse_hostport(a) if isinstance(a, str) else a for a in items]

        listen = addrs(udp_listen)
        if not (listen or udp_out or tcp_listen or serial_pty):
            listen = [("127.0.0.1", 0)]
        self._endpoints: list[Endpoint] = open_endpoints(listen, addrs(udp_out), addrs(tcp_listen))
        if serial_pty:
            self._endpoints.append(SerialPty())
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._control: socket.socket | None = None

        self._mav = mav.MAVLink(None, srcSystem=c.sysid, srcComponent=c.compid)
        self._parsers: dict[object, Any] = {}
        self._frame = GeoFrame(c.origin_lat, c.origin_lon, c.origin_alt_m)
        self._origin = EkfOrigin(c.origin_lat, c.origin_lon, c.origin_alt_m)
        self._home = (c.start_east_m, c.start_north_m)

        # Truth: true metres on the origin's tangent plane, compass heading, forward speed.
        self._e, self._n = c.start_east_m, c.start_north_m
        self._psi = math.radians(c.start_heading_deg)
        self._v = 0.0
        self._r = 0.0

        self._mode = c.initial_mode
        self._armed = c.armed
        self._boot = time.monotonic()
        # GUIDED state (ModeGuided): submode and its targets.
        self._submode = "stop"
        self._wp: tuple[float, float] | None = None  # (e, n) true metres
        self._send_reached = False
        self._have_att_target = False
        self._att_time = 0.0
        self._des_yaw = 0.0  # compass rad
        self._des_speed = 0.0
        self._des_rate = 0.0  # rad/s, positive clockwise (NED)
        self._pivoting = False
        # Streams: msgid -> interval (s) or None (off); next due time.
        self._intervals: dict[int, float | None] = {m: 1.0 / c.stream_hz for m in DEFAULT_STREAMS}
        self._intervals[mav.MAVLINK_MSG_ID_HEARTBEAT] = 1.0
        self._due: dict[int, float] = {}
        self._drop_until = 0.0
        self._mute_acks_until = 0.0
        self._last_gcs_hb: float | None = None
        self._fs_bits = False
        self._fs_start = 0.0
        self._fs_triggered = False
        self.counters: dict[str, int] = {}
        self._texts: list[tuple[float, int, str]] = []
        self._text_id = 0
        self._step = 1.0 / c.physics_hz
        self.fence = SimFence(c.fence_max_items)
        self._fence_breached = False
        self._fence_breaches = 0
        self._fence_breach_ms = 0
        self._limits = c.limits()
        self._next_step = 0.0

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> RoverSimulator:
        if self._thread is not None:
            return self
        with self._lock:
            self._boot = time.monotonic()
            self._next_step = self._boot
        self._thread = threading.Thread(target=self._run, name="mavsim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for ep in self._endpoints:
            ep.close()
        if self._control is not None:
            self._control.close()
            self._control = None

    close = stop

    def __enter__(self) -> RoverSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def addresses(self) -> list[tuple[str, int]]:
        return [ep.address for ep in self._endpoints]

    @property
    def udp_port(self) -> int:
        """The first UDP listen port (the driver connects with `udpout:127.0.0.1:PORT`)."""
        for ep in self._endpoints:
            if isinstance(ep, UdpListen):
                return ep.address[1]
        raise RuntimeError("the simulator has no UDP listen endpoint")

    @property
    def serial_device(self) -> str:
        """The pseudo-terminal a driver opens as the autopilot's serial port (serial_pty)."""
        for ep in self._endpoints:
            if isinstance(ep, SerialPty):
                return ep.device
        raise RuntimeError("the simulator has no serial endpoint")

    @property
    def connection(self) -> str:
        """A driver connection string for the first UDP listen endpoint."""
        return f"udpout:127.0.0.1:{self.udp_port}"

    # --- side channel -------------------------------------------------------------------------

    def set_mode_from_rc(self, mode: int | str) -> None:
        """Flip the RC mode switch: the mode changes whatever the GCS or companion wants."""
        number = mode_number(mode)
        with self._lock:
            if not self._set_mode(number, reason="RC"):
                raise ValueError(f"mode {mode!r} could not be entered now")

    def set_armed_from_rc(self, armed: bool) -> None:
        with self._lock:
            if armed and not self._prearm_ok(time.monotonic()):
                raise ValueError("pre-arm checks have not passed yet")
            self._armed = armed

    def reboot(self) -> None:
        """Restart the autopilot: INITIALISING, disarmed, back at home, the boot timeline and
        time_boot_ms from zero, stream rates back to their defaults (as SITL's reboot)."""
        with self._lock:
            c = self.config
            self._boot = time.monotonic()
            self._next_step = self._boot
            self._mode = INITIALISING
            self._armed = False
            self._e, self._n = self._home
            self._psi = math.radians(c.start_heading_deg)
            self._v = self._r = 0.0
            self._submode, self._wp = "stop", None
            self._have_att_target = False
            self._intervals = {m: 1.0 / c.stream_hz for m in DEFAULT_STREAMS}
            self._intervals[mav.MAVLINK_MSG_ID_HEARTBEAT] = 1.0
            self._due.clear()
            self._count("reboot")

    def drop_link(self, seconds: float) -> None:
        """Radio out of range: nothing goes out and everything that comes in is lost."""
        with self._lock:
            self._drop_until = time.monotonic() + max(0.0, seconds)

    def mute_acks(self, seconds: float) -> None:
        """Commands still act but their COMMAND_ACKs are lost (a lossy radio's one way)."""
        with self._lock:
            self._mute_acks_until = time.monotonic() + max(0.0, seconds)

    def inject_raw(self, data: bytes) -> None:
        """Put raw bytes on the link towards every peer (garbage, corrupted frames)."""
        with self._lock:
            for ep in self._endpoints:
                ep.send(data)

    def inject_message(self, msg: Any, src_system: int, src_component: int) -> None:
        """Send a message as if another system/component on the link had sent it."""
        other = mav.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.inject_raw(bytes(msg.pack(other)))

    def statustexts(self) -> list[str]:
        with self._lock:
            return [t for _, _, t in self._texts]

    def snapshot(self) -> SimSnapshot:
        with self._lock:
            now = time.monotonic()
            lat, lon = self._frame.to_wgs84(self._e, self._n)
            return SimSnapshot(
                time_s=now - self._boot,
                mode=MODE_NAMES.get(self._mode, str(self._mode)),
                armed=self._armed,
                submode=self._submode if self._mode == GUIDED else "",
                east_m=self._e,
                north_m=self._n,
                lat=lat,
                lon=lon,
                speed=self._v,
                heading_deg=math.degrees(self._psi) % 360.0,
                yaw_rate=self._r,
                has_fix=self._has_fix(now),
                has_origin=self._has_origin(now),
                prearm_ok=self._prearm_ok(now),
                link_dropped=now < self._drop_until,
                gcs_failsafe=self._fs_triggered,
                wp_target=self._wp,
                counters=dict(self.counters),
                intervals_us={
                    k: -1 if v is None else int(v * 1e6) for k, v in self._intervals.items()
                },
            )

    def frame(self) -> GeoFrame:
        """The tangent plane at the EKF origin in which the truth is kept."""
        return self._frame

    # --- boot timeline ------------------------------------------------------------------------

    def _after(self, now: float, seconds: float) -> bool:
        return now - self._boot >= seconds * self.config.boot_scale

    def _has_fix(self, now: float) -> bool:
        return self._after(now, self.config.gps_fix_after_s)

    def _has_origin(self, now: float) -> bool:
        return self._after(now, self.config.origin_after_s)

    def _prearm_ok(self, now: float) -> bool:
        return self._after(now, self.config.prearm_after_s)

    # --- main loop ----------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._iterate()
            except Exception:  # the simulated autopilot must not die of one bad packet
                log.exception("mavsim iteration failed")
                self._count("internal_error")
                time.sleep(0.01)

    def _iterate(self) -> None:
        socks = [s for ep in self._endpoints for s in ep.sockets()]
        if self._control is not None:
            socks.append(self._control)
        timeout = max(0.0, min(self._next_step - time.monotonic(), 0.02))
        try:
            ready, _, _ = select.select(socks, [], [], timeout)
        except (OSError, ValueError):
            if self._stop.is_set():
                return
            ready = []
        with self._lock:
            now = time.monotonic()
            for sock in ready:
                if sock is self._control:
                    self._handle_control()
                    continue
                for ep in self._endpoints:
                    if sock in ep.sockets():
                        for key, data in ep.readable(sock):
                            self._receive(key, data, now)
                        break
            while self._next_step <= now:
                self._physics(self._step, self._next_step)
                self._next_step += self._step
            if now - self._next_step > 1.0:
                # Overrun after a stall: do not replay seconds of physics in a burst.
                self._next_step = now + self._step
            self._streams(now)

    # --- output -------------------------------------------------------------------------------

    def _send(self, msg: Any) -> None:
        now = time.monotonic()
        if now < self._drop_until or not self._after(now, self.config.heartbeat_after_s):
            return
        buf = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        for ep in self._endpoints:
            ep.send(buf)

    def _statustext(self, severity: int, text: str) -> None:
        self._texts.append((time.monotonic(), severity, text))
        log.info("STATUSTEXT %s", text)
        raw = text.encode()
        if len(raw) <= 50:
            self._send(self._mav.statustext_encode(severity, raw))
            return
        # Longer texts go out in 50-byte chunks sharing a non-zero id, as ArduPilot's
        # GCS::send_textv does on MAVLink2; a text filling the last chunk exactly gets an
        # empty terminating chunk.
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self._send(self._mav.statustext_encode(severity, chunk, self._text_id, seq))

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self._count(f"ack_{command}_{result}")
        if time.monotonic() < self._mute_acks_until:
            self._count("ack_muted")
            return
        self._send(self._mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    def _streams(self, now: float) -> None:
        for msgid, interval in self._intervals.items():
            if interval is None:
                continue
            due = self._due.get(msgid, now)
            if now >= due:
                self._emit(msgid, now)
                # No catch-up burst after a stall or a drop; keep the phase otherwise.
                self._due[msgid] = due + interval if now - due < interval else now + interval

    # --- input --------------------------------------------------------------------------------

    def _receive(self, key: object, data: bytes, now: float) -> None:
        if now < self._drop_until:
            self._count("dropped_in")
            return
        parser = self._parsers.get(key)
        if parser is None:
            parser = mav.MAVLink(None, srcSystem=self.config.sysid, srcComponent=self.config.compid)
            parser.robust_parsing = True
            self._parsers[key] = parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:
            self._count("parse_error")
            return
        for msg in msgs:
            self._handle(msg, now)

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.config.sysid):
            return False
        return target_component is None or target_component in (0, self.config.compid)

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._count("bad_data")
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self._count(f"rx_{kind}")
        if kind == "HEARTBEAT":
            # Only SYSID_MYGCS's heartbeat keeps the GCS failsafe at bay (GCS_MAVLINK).
            if src[0] == self.config.gcs_sysid:
                self._last_gcs_hb = now
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(msg.target_system, msg.target_component):
                self._command(msg, src, now)
        elif kind == "SET_MODE":
            if self._for_us(msg.target_system):
                ok = bool(msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._set_mode(
                    int(msg.custom_mode), reason="GCS"
                )
                # ArduPilot answers SET_MODE with a COMMAND_ACK whose command is the message id.
                self._ack(
                    mav.MAVLINK_MSG_ID_SET_MODE,
                    mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED,
                    src,
                )
        elif kind.startswith(("MISSION_", "PARAM_")):
            if self._for_us(msg.target_system, msg.target_component):
                for reply in self.fence.handle(msg, src):
                    self._send(reply)
        elif kind.startswith("SET_POSITION_TARGET_") and self._for_us(
            msg.target_system, msg.target_component
        ):
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                self._target_local(msg, now)
            elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
                self._target_global(msg, now)

    def _command(self, msg: Any, src: tuple[int, int], now: float) -> None:
        cmd = int(msg.command)
        p1, p2 = float(msg.param1), float(msg.param2)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            ok = bool(int(p1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self._set_mode(
                int(p2), reason="GCS"
            )
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED, src)
        elif cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 == 1.0:
                if self._armed:
                    self._ack(cmd, mav.MAV_RESULT_ACCEPTED, src)
                elif not self._prearm_ok(now) and int(p2) != 21196:
                    # The wording is ours; ArduPilot sends a "PreArm: ..." reason as text.
                    self._statustext(mav.MAV_SEVERITY_CRITICAL, "PreArm: EKF not ready")
                    self._ack(cmd, mav.MAV_RESULT_FAILED, src)
                else:
                    self._armed = True
                    self._statustext(mav.MAV_SEVERITY_INFO, "Arming motors")
                    self._ack(cmd, mav.MAV_RESULT_ACCEPTED, src)
            elif p1 == 0.0:
                if self._armed:
                    self._statustext(mav.MAV_SEVERITY_INFO, "Disarming motors")
                self._armed = False
                self._ack(cmd, mav.MAV_RESULT_ACCEPTED, src)
            else:
                self._ack(cmd, mav.MAV_RESULT_DENIED, src)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, interval_us = int(p1), p2
            if msgid not in STREAMABLE:
                self._ack(cmd, mav.MAV_RESULT_FAILED, src)
                return
            if interval_us < 0:
                self._intervals[msgid] = None
            elif interval_us == 0:
                default = 1.0 / self.config.stream_hz if msgid in DEFAULT_STREAMS else None
                self._intervals[msgid] = 1.0 if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT else default
            else:
                self._intervals[msgid] = interval_us / 1e6
            self._due.pop(msgid, None)
            # The rate holds until the autopilot restarts, not per connection (the note).
            self._ack(cmd, mav.MAV_RESULT_ACCEPTED, src)
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            if int(p1) in STREAMABLE:
                self._ack(cmd, mav.MAV_RESULT_ACCEPTED, src)
                self._emit(int(p1), now)
            else:
                self._ack(cmd, mav.MAV_RESULT_FAILED, src)
        else:
            self._ack(cmd, mav.MAV_RESULT_UNSUPPORTED, src)

    def _set_mode(self, number: int, reason: str) -> bool:
        now = time.monotonic()
        if number not in SIMULATED_MODES:
            self._statustext(mav.MAV_SEVERITY_WARNING, f"mavsim: mode {number} not simulated")
            return False
        if number in NEEDS_POSITION and not (self._has_fix(now) and self._has_origin(now)):
            # Rover::set_mode refuses modes that need a position without a good EKF.
            self._statustext(mav.MAV_SEVERITY_WARNING, "Flight mode change failed")
            return False
        if number == self._mode:
            # Rover::set_mode: asking for the current mode succeeds and re-enters nothing.
            return True
        log.info("mode %s -> %s (%s)", MODE_NAMES[self._mode], MODE_NAMES[number], reason)
        self._mode = number
        self._have_att_target = False
        self._pivoting = False
        if number == GUIDED:
            # ModeGuided::_enter starts in the Stop submode.
            self._submode = "stop"
            self._wp = None
        elif number == RTL:
            self._wp = self._home
            self._send_reached = True
        return True

    # --- physics ------------------------------------------------------------------------------

    def _physics(self, dt: float, now: float) -> None:
        c = self.config
        if self._mode == INITIALISING and self._has_fix(now):
            self._mode = c.initial_mode
        self._gcs_failsafe(now)
        self._fence_check()
        # MANUAL and HOLD stop the rover: there are no RC sticks here, so MANUAL means
        # throttle and steering centred.
        v_des, r_des = 0.0, 0.0
        if self._armed:
            if self._mode == GUIDED:
                v_des, r_des = self._guided(now)
            elif self._mode == RTL:
                v_des, r_des = self._navigate(now)
        body = Body(self._e, self._n, self._psi, self._v, self._r)
        if not self._armed:
            r_des = 0.0
        physics.step(body, v_des, r_des, dt, self._limits)
        self._e, self._n, self._psi, self._v, self._r = (
            body.east,
            body.north,
            body.psi,
            body.speed,
            body.rate,
        )

    def _fence_check(self) -> None:
        # AC_Fence + Rover::fence_check: a new breach, armed, triggers FENCE_ACTION (2 = Hold;
        # 1 = RTL, which here would leave the field, so Hold too).
        lat, lon = self._frame.to_wgs84(self._e, self._n)
        breached = self._armed and self.fence.breached(lat, lon)
        if breached and not self._fence_breached:
            self._count("fence_breach")
            self._fence_breaches += 1
            self._fence_breach_ms = int((time.monotonic() - self._boot) * 1000) & 0xFFFFFFFF
            self._statustext(mav.MAV_SEVERITY_CRITICAL, "Fence Breached")
            if int(self.fence.params["FENCE_ACTION"]) != 0 and self._mode != HOLD:
                self._set_mode(HOLD, reason="fence")
        self._fence_breached = breached

    def _gcs_failsafe(self, now: float) -> None:
        c = self.config
        # Rover::gcs_failsafe_check: off unless FS_GCS_ENABLE, and only once a GCS was seen.
        if not c.fs_gcs_enable or self._last_gcs_hb is None:
            return
        on = now - self._last_gcs_hb >= c.fs_gcs_timeout_s
        if on and not self._fs_bits:
            self._fs_start = now
        if not on and self._fs_bits and self._fs_triggered:
            # Rover::failsafe_trigger: says so, but stays in whatever mode it switched to.
            self._statustext(mav.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")
        self._fs_bits = on
        if not on:
            self._fs_triggered = False
            return
        if (
            not self._fs_triggered
            and now - self._fs_start > c.fs_timeout_s
            and self._mode not in (RTL, HOLD)
        ):
            self._fs_triggered = True
            self._statustext(mav.MAV_SEVERITY_WARNING, "GCS Failsafe")
            self._set_mode(HOLD, reason="GCS failsafe")
