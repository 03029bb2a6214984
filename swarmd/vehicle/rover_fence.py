"""Fences the autopilot enforces, sans I/O: the MAVLink mission protocol for mission_type FENCE.

The workspace goes up as an inclusion polygon (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
param1 = the polygon's vertex count), obstacles as exclusion polygons (..._EXCLUSION). Then
FENCE_TYPE (polygon), FENCE_ACTION (Hold) and FENCE_ENABLE are set, each confirmed by its
PARAM_VALUE echo, and the fence is read back (MISSION_REQUEST_LIST) and compared item by item.
A new set of polygons (`want`) starts it all again. Stages, in order:
idle -> uploading -> setting_params -> verifying -> verified (or failed after the attempts).

The workspace fence comes first, always: the exclusions that would take the upload past
`max_points` vertices are left out (counted `fence_exclusions_dropped`, the last ones
first), and when the autopilot refuses an upload that has exclusions (MISSION_ACK not
ACCEPTED: its fence storage is full, say) the workspace's inclusion polygon goes up alone
(`fence_refused`), so an obstacle too many never takes the field's fence down with it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from enum import StrEnum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.base import DriverCounters

log = logging.getLogger("swarmd.vehicle.mavlink")

FENCE = mavlink2.MAV_MISSION_TYPE_FENCE
LatLon = tuple[float, float]
Polygon = tuple[LatLon, ...]
FENCE_MESSAGES = frozenset(
    {
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "PARAM_VALUE",
    }
)
# (command, vertex count, lat e7, lon e7): what is compared on read-back.
Item = tuple[int, int, int, int]


class FenceStage(StrEnum):
    IDLE = "idle"
    UPLOADING = "uploading"
    PARAMS = "setting_params"
    VERIFYING = "verifying"
    VERIFIED = "verified"
    FAILED = "failed"


def fence_items(inclusion: Sequence[Polygon], exclusions: Sequence[Polygon]) -> list[Item]:
    """The mission items of these polygons, in upload order.

    Raises:
        ValueError: a polygon with fewer than 3 vertices.
    """
    items: list[Item] = []
    for command, polygons in (
        (ar.CMD_FENCE_VERTEX_INCLUSION, inclusion),
        (ar.CMD_FENCE_VERTEX_EXCLUSION, exclusions),
    ):
        for polygon in polygons:
            if len(polygon) < 3:
                raise ValueError(f"a fence polygon needs >= 3 vertices, got {len(polygon)}")
            for lat, lon in polygon:
                items.append((command, len(polygon), round(lat * 1e7), round(lon * 1e7)))
    return items


def _polygon_count(items: Sequence[Item], command: int) -> int:
    """How many polygons of `command` the items hold (each item carries its polygon's size)."""
    count = index = 0
    while index < len(items):
        if items[index][0] == command:
            count += 1
        index += max(1, items[index][1])
    return count


class FenceSync:
    """The fence conversation (see the module docstring); `max_points` bounds the vertices
    of one upload (the workspace's included whatever the bound)."""

    def __init__(
        self, counters: DriverCounters, timeout_s: float, attempts: int, max_points: int = 255
    ) -> None:
        self.counters = counters
        self.timeout_s = timeout_s
        self.attempts = attempts
        self.max_points = max_points
        self.stage = FenceStage.IDLE
        self.items: list[Item] = []
        """What is being (or was last) uploaded."""
        self.wanted: list[Item] = []
        """What `want` was last given, exclusions the bound or the autopilot left out included."""
        self.exclusions_dropped = 0
        """Exclusion polygons of `wanted` not in `items` (the bound's or the autopilot's)."""
        self._inclusion: list[Item] = []
        self.started_at: float | None = None
        self.verified_after_s: float | None = None
        self._sent_at = 0.0
        self._tries = 0
        self._params: list[tuple[str, float]] = []
        self._read: dict[int, Item] = {}
        self._read_count: int | None = None
        self._uploads = 0

    def want(self, inclusion: Sequence[Polygon], exclusions: Sequence[Polygon] = ()) -> bool:
        """Polygons to enforce; True if they differ from the current set (a refresh starts)."""
        items = fence_items(inclusion, exclusions)
        if items == self.wanted and self.stage is not FenceStage.FAILED:
            return False
        self.wanted = items
        self._inclusion = fence_items(inclusion, ())
        kept = list(exclusions)
        while kept and len(fence_items(inclusion, kept)) > self.max_points:
            kept.pop()
        self.exclusions_dropped = len(exclusions) - len(kept)
        if self.exclusions_dropped:
            log.warning(
                "mavlink: fence: %d of %d exclusion polygons left out (over %d vertices)",
                self.exclusions_dropped,
                len(exclusions),
                self.max_points,
            )
            self.counters.count("fence_exclusions_dropped")
        self.items = fence_items(inclusion, kept)
        self.stage = FenceStage.IDLE
        self._uploads = 0
        return True

    def restart(self) -> None:
        """Upload and verify again (an autopilot reboot, a link that came back)."""
        if self.items:
            self.stage = FenceStage.IDLE
            self._uploads = 0

    # --- the conversation -----------------------------------------------------------------

    def tick(self, now: float, target: tuple[int, int]) -> list[Any]:
        if self.stage is FenceStage.IDLE and self.items:
            self._uploads += 1
            if self._uploads > self.attempts:
                self.counters.count("fence_failed")
                self.stage = FenceStage.FAILED
                return []
            self._tries = 0
            self.started_at = now
            self.verified_after_s = None
            return self._upload(now, target)
        if self.stage in (FenceStage.IDLE, FenceStage.VERIFIED, FenceStage.FAILED):
            return []
        if now - self._sent_at < self.timeout_s:
            return []
        if self._tries >= self.attempts:
            log.warning("mavlink: fence %s: no answer after %d tries", self.stage, self._tries)
            self.counters.count("fence_failed")
            self.stage = FenceStage.FAILED
            return []
        if self.stage is FenceStage.UPLOADING:
            return self._upload(now, target)
        if self.stage is FenceStage.PARAMS:
            return self._set_params(now, target)
        return self._read_back(now, target)

    def feed(self, msg: Any, now: float, target: tuple[int, int]) -> list[Any]:
        kind = msg.get_type()
        if kind == "PARAM_VALUE":
            return self._on_param(msg, now, target)
        if getattr(msg, "mission_type", None) != FENCE:
            return []
        if (
            kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
            and self.stage is FenceStage.UPLOADING
        ):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                return []
            self._sent_at = now
            return [self._item_msg(seq, target)]
        if kind == "MISSION_ACK" and self.stage is FenceStage.UPLOADING:
            if int(msg.type) != mavlink2.MAV_MISSION_ACCEPTED:
                self.counters.count("fence_refused")
                if len(self.items) > len(self._inclusion):
                    # The workspace alone, then: keep the field's fence up at least.
                    log.warning(
                        "mavlink: fence upload refused (MISSION_ACK %d); the workspace "
                        "fence alone, without its exclusions",
                        int(msg.type),
                    )
                    self.exclusions_dropped = _polygon_count(
                        self.wanted, ar.CMD_FENCE_VERTEX_EXCLUSION
                    )
                    self.items = list(self._inclusion)
                    self.stage = FenceStage.IDLE
                    self._uploads = 0
                    return []
                log.warning("mavlink: fence upload refused (MISSION_ACK %d)", int(msg.type))
                self.stage = FenceStage.FAILED
                return []
            self._params = [
                (ar.PARAM_FENCE_TYPE, float(ar.FENCE_TYPE_POLYGON)),
                (ar.PARAM_FENCE_ACTION, float(ar.FENCE_ACTION_HOLD)),
                (ar.PARAM_FENCE_ENABLE, 1.0),
            ]
            self.stage = FenceStage.PARAMS
            self._tries = 0
            return self._set_params(now, target)
        if kind == "MISSION_COUNT" and self.stage is FenceStage.VERIFYING:
            self._read_count = int(msg.count)
            self._read.clear()
            return self._request_next(now, target)
        if kind == "MISSION_ITEM_INT" and self.stage is FenceStage.VERIFYING:
            self._read[int(msg.seq)] = (
                int(msg.command),
                round(float(msg.param1)),
                int(msg.x),
                int(msg.y),
            )
            return self._request_next(now, target)
        return []

    # --- steps ----------------------------------------------------------------------------

    def _upload(self, now: float, target: tuple[int, int]) -> list[Any]:
        self.stage = FenceStage.UPLOADING
        self._tries += 1
        self._sent_at = now
        return [mavlink2.MAVLink_mission_count_message(*target, len(self.items), FENCE)]

    def _item_msg(self, seq: int, target: tuple[int, int]) -> Any:
        command, count, lat, lon = self.items[seq]
        return mavlink2.MAVLink_mission_item_int_message(
            *target, seq, mavlink2.MAV_FRAME_GLOBAL, command, 0, 0, count, 0, 0, 0, lat, lon, 0.0,
            FENCE,
        )  # fmt: skip

    def _set_params(self, now: float, target: tuple[int, int]) -> list[Any]:
        if not self._params:
            return self._read_back(now, target, first=True)
        self._tries += 1
        self._sent_at = now
        name, value = self._params[0]
        return [
            mavlink2.MAVLink_param_set_message(
                *target, name.encode(), value, mavlink2.MAV_PARAM_TYPE_INT8
            )
        ]

    def _on_param(self, msg: Any, now: float, target: tuple[int, int]) -> list[Any]:
        if self.stage is not FenceStage.PARAMS or not self._params:
            return []
        raw = msg.param_id
        name = (raw if isinstance(raw, str) else bytes(raw).decode(errors="replace")).rstrip("\x00")
        wanted, value = self._params[0]
        if name != wanted:
            return []
        if abs(float(msg.param_value) - value) > 1e-3:
            log.warning("mavlink: %s stays %g (asked %g)", name, msg.param_value, value)
            self.counters.count("fence_param_refused")
            self.stage = FenceStage.FAILED
            return []
        self._params.pop(0)
        self._tries = 0
        return self._set_params(now, target)

    def _read_back(self, now: float, target: tuple[int, int], first: bool = False) -> list[Any]:
        if first:
            self._tries = 0
        self.stage = FenceStage.VERIFYING
        self._tries += 1
        self._sent_at = now
        self._read_count = None
        self._read.clear()
        return [mavlink2.MAVLink_mission_request_list_message(*target, FENCE)]

    def _request_next(self, now: float, target: tuple[int, int]) -> list[Any]:
        assert self._read_count is not None
        self._sent_at = now
        for seq in range(self._read_count):
            if seq not in self._read:
                return [mavlink2.MAVLink_mission_request_int_message(*target, seq, FENCE)]
        done = mavlink2.MAVLink_mission_ack_message(*target, mavlink2.MAV_MISSION_ACCEPTED, FENCE)
        got = [self._read[seq] for seq in range(self._read_count)]
        if got == self.items:
            self.stage = FenceStage.VERIFIED
            if self.started_at is not None:
                self.verified_after_s = now - self.started_at
            log.info(
                "mavlink: fence of %d vertices uploaded, enabled (Hold) and verified in %.2f s",
                len(self.items),
                self.verified_after_s or 0.0,
            )
        else:
            log.warning("mavlink: fence read back differs from what was uploaded; again")
            self.counters.count("fence_mismatch")
            self.stage = FenceStage.IDLE
        return [done]
