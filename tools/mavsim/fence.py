"""The simulated autopilot's geofence: the mission protocol for mission_type FENCE, the
FENCE_* parameters, and enforcement (AC_Fence polygon checks; Rover's FENCE_ACTION 2 = Hold).

Vertices are kept as the uploader sent them (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION /
_EXCLUSION, param1 = the polygon's vertex count, lat/lon x 1e7), and read back the same way.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

FENCE = mav.MAV_MISSION_TYPE_FENCE
INCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
POLYGON_BIT = 4
# ArduRover's defaults (AC_Fence): off; FENCE_TYPE all; FENCE_ACTION 1 (RTL, else Hold).
DEFAULT_PARAMS = {"FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0, "FENCE_ACTION": 1.0}


def inside(point: tuple[float, float], polygon: list[tuple[float, float]]) -> bool:
    """Ray casting on (lat, lon): fine for fields a few km across, away from the poles."""
    y, x = point
    hit = False
    for i, (y1, x1) in enumerate(polygon):
        y2, x2 = polygon[i - 1]
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1) + x1:
            hit = not hit
    return hit


class SimFence:
    """The fence; an upload of more than `max_items` items is refused with
    MAV_MISSION_NO_SPACE (AC_PolyFence_loader: the fence storage is full), the fence it had
    kept as it was."""

    def __init__(self, max_items: int = 255) -> None:
        self.max_items = max_items
        self.params = dict(DEFAULT_PARAMS)
        self.items: list[Any] = []
        self._incoming: list[Any] | None = None
        self._expected = 0

    # --- protocol: returns the replies ----------------------------------------------------

    def handle(self, msg: Any, src: tuple[int, int]) -> list[Any]:
        kind = msg.get_type()
        if kind == "PARAM_SET":
            name = _name(msg.param_id)
            if name in self.params:
                self.params[name] = float(msg.param_value)
            return [self._param_value(name)] if name in self.params else []
        if kind == "PARAM_REQUEST_READ":
            name = _name(msg.param_id)
            return [self._param_value(name)] if name in self.params else []
        if getattr(msg, "mission_type", None) != FENCE:
            return []
        if kind == "MISSION_COUNT":
            if int(msg.count) > self.max_items:
                self._incoming = None
                return [self._ack(src, mav.MAV_MISSION_NO_SPACE)]
            self._expected = int(msg.count)
            self._incoming = []
            if self._expected == 0:
                self.items = []
                return [self._ack(src, mav.MAV_MISSION_ACCEPTED)]
            return [mav.MAVLink_mission_request_int_message(src[0], src[1], 0, FENCE)]
        if kind == "MISSION_ITEM_INT" and self._incoming is not None:
            seq = int(msg.seq)
            if seq != len(self._incoming):
                # Out of order: ask again for the one we need (the protocol's retry).
                return [
                    mav.MAVLink_mission_request_int_message(
                        src[0], src[1], len(self._incoming), FENCE
                    )
                ]
            if int(msg.command) not in (INCLUSION, EXCLUSION):
                self._incoming = None
                return [self._ack(src, mav.MAV_MISSION_UNSUPPORTED)]
            self._incoming.append(msg)
            if len(self._incoming) < self._expected:
                return [
                    mav.MAVLink_mission_request_int_message(
                        src[0], src[1], len(self._incoming), FENCE
                    )
                ]
            self.items, self._incoming = self._incoming, None
            return [self._ack(src, mav.MAV_MISSION_ACCEPTED)]
        if kind == "MISSION_REQUEST_LIST":
            return [mav.MAVLink_mission_count_message(src[0], src[1], len(self.items), FENCE)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                return [self._ack(src, mav.MAV_MISSION_INVALID_SEQUENCE)]
            it = self.items[seq]
            return [
                mav.MAVLink_mission_item_int_message(
                    src[0], src[1], seq, it.frame, it.command, 0, 0,
                    it.param1, 0, 0, 0, it.x, it.y, 0.0, FENCE,
                )
            ]  # fmt: skip
        return []

    # --- enforcement ----------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        return bool(self.params["FENCE_ENABLE"]) and bool(
            int(self.params["FENCE_TYPE"]) & POLYGON_BIT
        )

    def breached(self, lat: float, lon: float) -> bool:
        if not self.enabled or not self.items:
            return False
        inclusions, exclusions = self._polygons()
        point = (lat, lon)
        if inclusions and not any(inside(point, p) for p in inclusions):
            return True
        return any(inside(point, p) for p in exclusions)

    def _polygons(self) -> tuple[list[list[tuple[float, float]]], list[list[tuple[float, float]]]]:
        inclusions: list[list[tuple[float, float]]] = []
        exclusions: list[list[tuple[float, float]]] = []
        i = 0
        while i < len(self.items):
            first = self.items[i]
            count = max(1, round(float(first.param1)))
            polygon = [(it.x / 1e7, it.y / 1e7) for it in self.items[i : i + count]]
            (inclusions if first.command == INCLUSION else exclusions).append(polygon)
            i += count
        return inclusions, exclusions

    def _param_value(self, name: str) -> Any:
        index = list(self.params).index(name)
        return mav.MAVLink_param_value_message(
            name.encode(), self.params[name], mav.MAV_PARAM_TYPE_INT8, len(self.params), index
        )

    @staticmethod
    def _ack(src: tuple[int, int], result: int) -> Any:
        return mav.MAVLink_mission_ack_message(src[0], src[1], result, FENCE)


def _name(raw: Any) -> str:
    text = raw if isinstance(raw, str) else bytes(raw).decode(errors="replace")
    return text.rstrip("\x00")
