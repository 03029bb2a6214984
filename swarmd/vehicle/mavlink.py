"""MAVLink driver: one rover's ArduRover autopilot in GUIDED mode, through pymavlink.

The conversation itself (phases, setup, overrides, commands, targets) is `RoverLink`, sans
I/O (`swarmd.vehicle.roverlink`). This module owns the rest: the transport, the parser and
encoder, and one I/O thread started by `start()` that reads, feeds the link, ticks it, and
writes what it returns. `read`, `send`, `stop` and `request_resume` only touch the link under a
lock, so none blocks on the link; what they produce goes out within one I/O turn (<= 10 ms).
`close()` waits (at most `stop_ack_timeout_s`, the stop budget) for a HOLD in flight to land.

Frames: see `swarmd.geodesy`. LOCAL_POSITION_NED is relative to the EKF origin and in
ArduPilot's own projection, so it is converted through WGS84, never added as an offset.
"""

from __future__ import annotations

import logging
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.geodesy import GeoFrame
from swarmd.vehicle.ardurover import mode_name
from swarmd.vehicle.base import DriverCounters, VehicleCommand, VehicleState
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.model import VehicleModel
from swarmd.vehicle.roverlink import LinkStep, Phase, RoverLink
from swarmd.vehicle.transports import Transport, open_transport
from swarmd.workspace import Workspace

log = logging.getLogger(__name__)

__all__ = ["MavlinkVehicle", "mode_name"]

_IO_TICK_S = 0.01


class MavlinkVehicle:
    """`swarmd.vehicle.base.Vehicle` for an ArduRover autopilot over MAVLink.

    `frame` and `workspace` come from `swarmd.geodesy.workspace_from_corners`: positions are
    reported, and targets are bounded, in the workspace's EN metres.
    """

    def __init__(
        self,
        config: MavlinkConfig,
        frame: GeoFrame,
        workspace: Workspace,
        model: VehicleModel | None = None,
    ) -> None:
        self.config = config
        self.frame = frame
        self.workspace = workspace
        self.counters = DriverCounters()
        self.link = RoverLink(config, frame, workspace, self.counters, model)
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._transport: Transport | None = None
        self._outbox: deque[Any] = deque()
        self._ready_logged = False
        self._started_at = 0.0
        # Encoder (I/O thread only: it owns the sequence number) and parser.
        self._mav = mavlink2.MAVLink(
            None, srcSystem=config.source_system, srcComponent=config.source_component
        )
        self._parser = mavlink2.MAVLink(
            None, srcSystem=config.source_system, srcComponent=config.source_component
        )
        self._parser.robust_parsing = True

    # --- Vehicle interface --------------------------------------------------------------------

    def start(self, now: float) -> None:
        """Open the link and start the I/O thread; returns at once.

        No autopilot yet is the phase "waiting_for_autopilot", never an error. Raises OSError
        only if the connection cannot be opened at all (a UDP port in use).
        """
        if self._thread is not None:
            return
        self._closing.clear()
        self._transport = open_transport(self.config)
        self._started_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
        self._thread.start()

    def read(self, now: float) -> VehicleState:
        with self._lock:
            return self.link.state(time.monotonic(), now)

    def send(self, command: VehicleCommand, now: float) -> None:
        self._call(lambda mono: self.link.command(command, mono), "send")

    def stop(self, now: float) -> None:
        self._call(self.link.stop, "stop")

    def request_resume(self, now: float) -> None:
        self._call(self.link.resume, "resume")

    def close(self) -> None:
        """Wait (bounded) for a HOLD in flight to be acknowledged, then close the link."""
        deadline = time.monotonic() + self.config.stop_ack_timeout_s + 0.1
        with self._lock:
            while (
                self.link.phase is Phase.STOPPING
                and self._thread is not None
                and self._thread.is_alive()
            ):
                left = deadline - time.monotonic()
                if left <= 0:
                    log.warning("mavlink: closing without the HOLD's COMMAND_ACK")
                    break
                self._changed.wait(left)
        self._closing.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
            if self._thread.is_alive():
                log.warning("mavlink: I/O thread did not stop within 1 s")
        self._thread = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def set_exclusion_zones(self, polygons_en: list[list[tuple[float, float]]]) -> bool:
        """Obstacles (EN metres polygons) the autopilot's fence keeps the rover out of.

        True if the set changed (the fence is uploaded and verified again).

        Raises:
            ValueError: a polygon with fewer than 3 vertices.
        """
        with self._lock:
            return self.link.set_fence_exclusions(polygons_en)

    def fence_status(self) -> tuple[str, float | None]:
        """The fence's stage ("verified", ...) and seconds from upload start to verified."""
        with self._lock:
            return str(self.link.fence.stage), self.link.fence.verified_after_s

    # --- for tests and tools ------------------------------------------------------------------

    def statustexts(self) -> list[str]:
        """The autopilot's latest STATUSTEXTs (oldest first), also logged as they come."""
        with self._lock:
            return list(self.link.tm.texts)

    def wait_for(self, predicate: Callable[[VehicleState], bool], timeout: float) -> bool:
        """Block until `predicate(read())` holds or `timeout` passes; True if it held."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while True:
                mono = time.monotonic()
                if predicate(self.link.state(mono, mono)):
                    return True
                if mono >= deadline:
                    return False
                self._changed.wait(min(0.05, deadline - mono))

    # --- internals ----------------------------------------------------------------------------

    def _call(self, fn: Callable[[float], LinkStep], what: str) -> None:
        with self._lock:
            try:
                step = fn(time.monotonic())
            except Exception:
                # The control loop must never see an exception from here.
                log.exception("mavlink: %s failed", what)
                self.counters.count(f"{what}_error")
                return
            self._outbox.extend(step.messages)
            self._changed.notify_all()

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
        transport.service(time.monotonic())
        fd = transport.fileno()
        if fd is not None:
            try:
                select.select([fd], [], [], _IO_TICK_S)
            except (OSError, ValueError):
                time.sleep(_IO_TICK_S)
        else:
            time.sleep(_IO_TICK_S)
        out: list[Any] = []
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
                    out.extend(self.link.feed(msg, time.monotonic()).messages)
        with self._lock:
            mono = time.monotonic()
            out.extend(self.link.tick(mono).messages)
            out.extend(self._outbox)
            self._outbox.clear()
            self._log_readiness(mono)
            self._changed.notify_all()
        for msg in out:
            buf = bytes(msg.pack(self._mav))
            self._mav.seq = (self._mav.seq + 1) % 256
            transport.send(buf)

    def _log_readiness(self, mono: float) -> None:
        if self._ready_logged or self.link.phase is Phase.WAITING:
            return
        if self.link.commanding(mono):
            self._ready_logged = True
        elif mono - self._started_at >= self.config.ready_timeout_s:
            self._ready_logged = True
            log.warning(
                "mavlink: not ready after %.0f s (%s); carrying on",
                self.config.ready_timeout_s,
                self.link.detail(mono),
            )
