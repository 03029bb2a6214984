"""Messages the swarm exchanges, as immutable, strictly validated pydantic models.

Positions are in workspace units: the workspace is ``[0, L1] x [0, L2]`` with the
longer side scaled to 1, so the same numbers mean the same thing on a 50 m bench and
a 2 km field. Every float must be finite: one NaN from a peer would otherwise poison
every agent's coverage estimate.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .geometry import polygon_area, polygon_crossing
from .keys import (
    ID_RE,
    MAX_K,
    MAX_PEERS,
    MAX_REGION_POINTS,
    MAX_REGIONS,
    MAX_ZONE_VERTICES,
    validate_id,
)
from .limits import (
    MAX_CK_WEIGHT_S,
    MAX_DURATION_MS,
    MAX_HEADING,
    MAX_METRIC,
    MAX_RATE_HZ,
    MAX_REVISION,
    MAX_SPEED,
    MAX_TIME_S,
    MAX_VARIANCE,
    MAX_WEIGHT,
    MIN_TIME_S,
    MIN_VARIANCE,
    MIN_WEIGHT,
    POSITION_TOLERANCE,
    STATE_POSITION_MARGIN,
    WORKSPACE_SIZE,
)

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

# numpy is imported lazily so the protocol stays usable (e.g. by operator tools)
# without it; only the array helpers of CkUpdate need it.

FLOAT32_MAX = 3.4028234663852886e38
"""Largest finite float32; c_k coefficients travel as float32."""

MAX_COUNT = 2**63 - 1
"""Upper bound for counters so every valid message can be packed as msgpack int64."""

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(allow_inf_nan=False, ge=0)]
PosFloat = Annotated[float, Field(allow_inf_nan=False, gt=0)]
Count = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Coefficient = Annotated[float, Field(allow_inf_nan=False, ge=-FLOAT32_MAX, le=FLOAT32_MAX)]
Variance = Annotated[float, Field(allow_inf_nan=False, ge=MIN_VARIANCE, le=MAX_VARIANCE)]
"""A Gaussian's variance, units squared: sd from a tenth of a raster cell to the workspace."""
Weight = Annotated[float, Field(allow_inf_nan=False, ge=MIN_WEIGHT, le=MAX_WEIGHT)]
"""A relative weight within its group, in [1e-3, 1e3]."""
Revision = Annotated[int, Field(ge=0, le=MAX_REVISION)]
"""A revision or sequence number, in [0, 2**53 - 1]; steps are checked by the receiver
(`protocol.limits.check_revision`, `check_seq`)."""
Timestamp = Annotated[float, Field(allow_inf_nan=False, ge=MIN_TIME_S, le=MAX_TIME_S)]
"""Sender's clock, seconds since the epoch (or a simulation's start), in [0, 1e10]; the
window around the receiver's clock is checked by the receiver (`protocol.limits.check_time`)."""
CkWeight = Annotated[float, Field(allow_inf_nan=False, ge=0, le=MAX_CK_WEIGHT_S)]
Duration = Annotated[float, Field(allow_inf_nan=False, ge=0, le=MAX_DURATION_MS)]
Coordinate = Annotated[
    float,
    Field(allow_inf_nan=False, ge=-POSITION_TOLERANCE, le=WORKSPACE_SIZE + POSITION_TOLERANCE),
]
StateCoordinate = Annotated[
    float,
    Field(
        allow_inf_nan=False,
        ge=-STATE_POSITION_MARGIN,
        le=WORKSPACE_SIZE + STATE_POSITION_MARGIN,
    ),
]
PlanCoordinate = Annotated[int, Field(ge=0, le=65535)]
"""One quantized plan coordinate: 0 is the workspace's lower edge, 65535 its upper one."""
MAX_PLAN_POINTS = 32
"""Most points a shared plan may hold."""
Latitude = Annotated[float, Field(allow_inf_nan=False, ge=-90, le=90)]
Longitude = Annotated[float, Field(allow_inf_nan=False, ge=-180, le=180)]

Point = tuple[Coordinate, Coordinate]
"""(x, y) in workspace units, inside [0, 1] x [0, 1] to `POSITION_TOLERANCE`."""
StatePoint = tuple[StateCoordinate, StateCoordinate]
"""(x, y) in workspace units, at most one workspace size outside [0, 1] x [0, 1]."""

PointSet = Annotated[tuple[Point, ...], Field(min_length=1, max_length=MAX_REGION_POINTS)]
Polygon = Annotated[tuple[Point, ...], Field(min_length=3, max_length=MAX_REGION_POINTS)]


def _id_checker(kind: str) -> AfterValidator:
    valid = ID_RE.fullmatch

    def check(value: str) -> str:
        # Every state names all its peers: the common case in one C call (strict models
        # hand over only str here), `validate_id` for the reason when it fails.
        if valid(value) is not None:
            return value
        try:
            return validate_id(kind, value)
        except ValueError as exc:
            # A custom error keeps pydantic's "Value error, " prefix out of the message
            # peers log; the reason goes through the context so braces in hostile ids
            # are never interpreted as a template.
            raise PydanticCustomError("invalid_id", "{reason}", {"reason": str(exc)}) from None

    return AfterValidator(check)


AgentId = Annotated[str, _id_checker("agent")]

_IDS_RE = re.compile(rf"{ID_RE.pattern}(?:/{ID_RE.pattern})*")
"""Valid ids joined by "/" (which no valid id contains)."""


def _check_agent_ids(value: tuple[str, ...]) -> tuple[str, ...]:
    """Every id valid, checked at once: a state names every peer (15 Python validator calls
    per state at 16 robots, one here). The ids are joined by "/" and matched by one regex;
    the count of "/" must be one less than the number of ids, so an id that itself holds a
    "/" (invalid) is never taken for two. Otherwise the first invalid id is named, its
    index in the error's context (`protocol.codec` puts it in the field's path)."""
    if value:
        joined = "/".join(value)
        if joined.count("/") == len(value) - 1 and _IDS_RE.fullmatch(joined) is not None:
            return value
    for index, item in enumerate(value):
        if ID_RE.fullmatch(item) is None:
            try:
                validate_id("agent", item)
            except ValueError as exc:
                raise PydanticCustomError(
                    "invalid_id", "{reason}", {"reason": str(exc), "index": index}
                ) from None
    return value


AgentIds = Annotated[tuple[str, ...], Field(max_length=MAX_PEERS), AfterValidator(_check_agent_ids)]
"""Agent ids, at most `MAX_PEERS` of them."""
OperatorId = Annotated[str, _id_checker("operator")]
EventId = Annotated[str, _id_checker("event")]
CommandId = Annotated[str, _id_checker("command")]
RoleId = Annotated[str, _id_checker("role")]
OriginId = Annotated[str, _id_checker("origin")]
ZoneId = Annotated[str, _id_checker("zone")]


class _Model(BaseModel):
    model_config = ConfigDict(
        strict=True, frozen=True, extra="forbid", use_attribute_docstrings=True
    )


FROM_FLOAT32: dict[str, bool] = {"coefficients_are_float32": True}
"""The validation context `protocol.codec` gives a `CkUpdate` whose coefficients it unpacked
from little-endian float32 bytes (the wire's form), so the model does not round them to
float32 again: they are float32 values already, and rounding would give the same bits."""


def _to_float32(values: Sequence[float]) -> tuple[float, ...]:
    n = len(values)
    return struct.unpack(f"<{n}f", struct.pack(f"<{n}f", *values))


class CkUpdate(_Model):
    """An agent's time-averaged trajectory statistics c_k, for peers to fuse.

    ``coefficients`` are rounded to float32 on construction because that is what the
    wire carries; the model then holds exactly what every peer will decode, so
    comparing a sent update with a received one is meaningful.
    """

    agent: AgentId
    seq: Revision
    """Advances with every update; the step is checked by the receiver (`check_seq`)."""
    time: Timestamp
    """Sender's clock, seconds, in [0, 1e10]."""
    weight: CkWeight
    """Seconds of trajectory the statistics represent, in [0, 1e7]; the receiver bounds it
    by how long the peer has been alive (`protocol.limits.check_ck_weight`)."""
    k: Annotated[int, Field(ge=1, le=MAX_K)]
    """Coefficients per dimension."""
    coefficients: tuple[Coefficient, ...]
    """k*k values, row-major (k1 major), each a finite float32; the receiver bounds them by
    its basis (`protocol.limits.check_ck_coefficients`)."""
    plan: Annotated[tuple[PlanCoordinate, ...], Field(max_length=2 * MAX_PLAN_POINTS)] = ()
    """The sender's intended path: x0, y0, x1, y1, ... quantized to 0..65535 over each side
    of the workspace (a resolution of 1/65535 of the side). Point 0 is where the sender is
    at ``time``, point i where it means to be ``i * plan_dt`` seconds later. At most
    ``MAX_PLAN_POINTS`` points; empty when the sender shares no plan."""
    plan_dt: Annotated[float, Field(allow_inf_nan=False, ge=1e-3, le=1)] = 0.1
    """Seconds between the plan's points, in [0.001, 1] (a control rate of 1 Hz to 1 kHz)."""

    @field_validator("plan")
    @classmethod
    def _check_plan(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if len(value) % 2:
            raise PydanticCustomError(
                "plan_length", "plan holds x, y pairs; got {got} values", {"got": len(value)}
            )
        return value

    @field_validator("coefficients")
    @classmethod
    def _check_coefficients(
        cls, value: tuple[float, ...], info: ValidationInfo
    ) -> tuple[float, ...]:
        k = info.data.get("k")
        # An invalid k has already been reported; a second, derived error would only
        # confuse whoever reads the first one.
        if isinstance(k, int) and len(value) != k * k:
            raise PydanticCustomError(
                "coefficients_length",
                "expected {expected} values for k={k}, got {got}",
                {"expected": k * k, "k": k, "got": len(value)},
            )
        if info.context is FROM_FLOAT32:
            return value  # `codec` unpacked them from float32 bytes: already float32
        return _to_float32(value)

    @classmethod
    def from_array(
        cls, agent: str, seq: int, time: float, weight: float, array: npt.ArrayLike
    ) -> CkUpdate:
        """Build an update from a (K, K) array indexed ``[k1, k2]``."""
        import numpy as np

        arr = np.asarray(array, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
            raise ValueError(f"coefficients must be a square (K, K) array, got {arr.shape}")
        return cls(
            agent=agent,
            seq=seq,
            time=float(time),
            weight=float(weight),
            k=int(arr.shape[0]),
            coefficients=tuple(arr.ravel(order="C").tolist()),
        )

    def as_array(self) -> npt.NDArray[np.float64]:
        """The coefficients as a fresh (K, K) float64 array indexed ``[k1, k2]``."""
        import numpy as np

        # fromiter: the floats as they are, without np.array's look at every item's type
        # (2-3 us of a c_k's receive on the loop's thread).
        values = self.coefficients
        return np.fromiter(values, dtype=np.float64, count=len(values)).reshape(self.k, self.k)


class VehicleInfo(_Model):
    mode: Annotated[str, Field(max_length=32)]
    """Autopilot mode name, e.g. "GUIDED", "HOLD", "MANUAL", "RTL", "SIM", "UNKNOWN"."""
    armed: bool
    healthy: bool
    link: bool
    commanding: bool
    """The daemon is driving the vehicle."""
    human_override: bool
    """Someone took the vehicle out of our mode, so we stopped commanding it."""
    detail: Annotated[str, Field(max_length=200)]
    phase: Annotated[str, Field(max_length=32)] = ""
    """The driver's phase: its readiness ("waiting_for_autopilot", "setup", "active",
    "human_override", "stopping", "stopped", "link_lost", "autopilot_rebooted",
    "fence_breach"; "" for a driver without phases, such as the in-process simulator)."""


class LoopStats(_Model):
    rate_hz: Annotated[float, Field(allow_inf_nan=False, gt=0, le=MAX_RATE_HZ)]
    """Loop rate, Hz, in (0, 1e4]."""
    ticks: Count
    overruns: Count
    jitter_ms_p99: Duration
    """Milliseconds, in [0, 1e9]."""
    last_tick_ms: Duration
    """Milliseconds, in [0, 1e9]."""
    rejected: Count
    """Bad messages rejected so far."""
    received: Count = 0
    """Messages taken from the bus so far (samples and replies, good or bad)."""
    received_bytes: Count = 0
    """Their payload bytes."""


class AgentState(_Model):
    agent: AgentId
    seq: Revision
    """Advances with every state; the step is checked by the receiver (`check_seq`)."""
    time: Timestamp
    """Sender's clock, seconds, in [0, 1e10]."""
    role: RoleId
    position: StatePoint
    """Workspace units, at most one workspace size outside the workspace."""
    lat: Latitude | None
    lon: Longitude | None
    heading: Annotated[float, Field(allow_inf_nan=False, ge=-MAX_HEADING, le=MAX_HEADING)]
    """Radians, ENU, counter-clockwise from east, |heading| <= 64 pi (not wrapped)."""
    speed: Annotated[float, Field(allow_inf_nan=False, ge=0, le=MAX_SPEED)]
    """Workspace units per second, in [0, 100]."""
    vehicle: VehicleInfo
    loop: LoopStats
    peers: AgentIds
    """Agents whose statistics this agent currently counts."""
    metric: Annotated[float, Field(allow_inf_nan=False, ge=0, le=MAX_METRIC)]
    """Ergodic metric of this agent's own view of the swarm, in [0, 1e12]."""
    phi_revision: Count
    events_known: Count
    command_id: CommandId | None
    digest: Annotated[str, Field(pattern=r"^[0-9a-f]{16}$")] = "0" * 16
    """A digest of the sender's books (every event's and command's id and revision): a peer
    whose own digest differs fetches what it lacks (anti-entropy gossip)."""


class Event(_Model):
    id: EventId
    kind: Literal["ee", "dd"]
    status: Literal["active", "cleared"]
    position: Point
    """Workspace units, inside [0, 1] x [0, 1] to 1e-6; the receiver also checks its own
    workspace."""
    sigma: tuple[Variance, Variance] = (0.01, 0.01)
    """Diagonal variances, workspace units squared, each in [1e-6, 1]: the standard
    deviation lies between a tenth of a raster cell and the workspace size."""
    weight: Weight = 1.0
    """Relative weight among the events of its kind, in [1e-3, 1e3]."""
    origin: OriginId
    """Agent or operator that raised the event; a signed event must be signed by it."""
    time: Timestamp
    """Originator's clock, seconds, in [0, 1e10]; no later than the receiver's clock plus
    `MAX_FUTURE_SKEW_S` (`check_time`)."""
    revision: Revision
    """In [0, 2**53 - 1]; advances by at most `MAX_REVISION_STEP` (`check_revision`)."""

    def _order(self) -> tuple[Any, ...]:
        # Fields after the spec'd ones (sigma, weight, origin) only matter when two
        # replicas hold different bodies under the same key tuple; including them
        # means such a pair still has exactly one winner everywhere.
        return (
            self.revision,
            self.status == "cleared",
            self.time,
            self.kind,
            self.position,
            self.sigma,
            self.weight,
            self.origin,
        )

    def supersedes(self, other: Event) -> bool:
        """Whether this replica of an event should replace ``other``.

        Higher revision wins; on equal revision a clear beats an activation, then
        later time, then the remaining fields, so every replica keeps the same one.
        """
        return self.id == other.id and self._order() > other._order()


class Region(_Model):
    """Either a set of points or a polygon, in workspace units, every point inside
    [0, 1] x [0, 1] to 1e-6 (parts outside a shorter workspace are ignored by the target)."""

    points: PointSet | None = None
    polygon: Polygon | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> Region:
        if (self.points is None) == (self.polygon is None):
            got = "neither" if self.points is None else "both"
            raise PydanticCustomError(
                "region_shape",
                "exactly one of points or polygon must be set, got {got}",
                {"got": got},
            )
        return self

    def _order(self) -> tuple[int, tuple[Point, ...]]:
        if self.points is not None:
            return (0, self.points)
        assert self.polygon is not None
        return (1, self.polygon)


class OperatorCommand(_Model):
    """An operator's coverage request; each operator has one live command."""

    id: CommandId
    operator: OperatorId
    """The operator who sent it; a signed command must be signed by that operator."""
    time: Timestamp
    """Operator's clock, seconds, in [0, 1e10]; no later than the receiver's clock plus
    `MAX_FUTURE_SKEW_S` (`check_time`)."""
    action: Literal["set", "clear"]
    regions: Annotated[tuple[Region, ...], Field(max_length=MAX_REGIONS)]
    """Non-empty for "set", empty for "clear"."""
    weight: Weight = 1.0
    """Weight of these regions against the other targets, in [1e-3, 1e3]."""
    revision: Revision
    """In [0, 2**53 - 1]; advances by at most `MAX_REVISION_STEP` (`check_revision`)."""

    @field_validator("regions")
    @classmethod
    def _check_regions(cls, value: tuple[Region, ...], info: ValidationInfo) -> tuple[Region, ...]:
        action = info.data.get("action")
        if action == "set" and not value:
            raise PydanticCustomError("regions_empty", "a 'set' command needs at least one region")
        if action == "clear" and value:
            raise PydanticCustomError("regions_not_empty", "a 'clear' command takes no regions")
        return value

    def _order(self) -> tuple[Any, ...]:
        # As for Event: the trailing fields only break ties between bodies that a
        # misbehaving tool published under the same (revision, time, id).
        return (
            self.revision,
            self.time,
            self.id,
            self.action == "clear",
            self.weight,
            tuple(r._order() for r in self.regions),
        )

    def supersedes(self, other: OperatorCommand) -> bool:
        """Whether this command should replace ``other`` as the operator's live one."""
        return self.operator == other.operator and self._order() > other._order()


MIN_ZONE_AREA = 1e-8
"""Smallest |area| of a zone polygon, workspace units squared (a 1e-4 x 1e-4 square: 1 cm on
a 100 m field); anything flatter is a line, which keeps nothing out."""


class Zone(_Model):
    """An operator's no-go zone: robots plan around it, the target density is zero inside it
    and each robot's autopilot holds it as an exclusion fence.

    Replicated like an `Event`: every revision on the zone's own key, the highest revision
    wins (`supersedes`), a clear is a new revision with ``status="cleared"``. Only an
    operator may originate one, signed like an `OperatorCommand`.
    """

    id: ZoneId
    polygon: Annotated[tuple[Point, ...], Field(min_length=3, max_length=MAX_ZONE_VERTICES)]
    """Vertices (x, y) in workspace units, each inside [0, 1] x [0, 1] to 1e-6 (the receiver
    also checks its own workspace), 3 to `MAX_ZONE_VERTICES` of them, either orientation, the
    closing edge implied; |area| at least `MIN_ZONE_AREA`; a simple polygon (no two edges
    touch or cross, `polygon_crossing`)."""
    status: Literal["active", "cleared"]
    operator: OperatorId
    """The operator who drew it; a signed zone must be signed by that operator."""
    time: Timestamp
    """Operator's clock, seconds, in [0, 1e10]; no later than the receiver's clock plus
    `MAX_FUTURE_SKEW_S` (`check_time`)."""
    revision: Revision
    """In [0, 2**53 - 1]; advances by at most `MAX_REVISION_STEP` (`check_revision`)."""

    @field_validator("polygon")
    @classmethod
    def _check_area(cls, value: tuple[Point, ...]) -> tuple[Point, ...]:
        area = abs(polygon_area(value))
        if area < MIN_ZONE_AREA:
            raise PydanticCustomError(
                "zone_area",
                "zone polygon has area {area} units^2, at least {least} needed",
                {"area": f"{area:.3g}", "least": f"{MIN_ZONE_AREA:g}"},
            )
        crossing = polygon_crossing(value)
        if crossing is not None:
            # Inside and outside of a crossed outline depend on the fill rule; a fence
            # loader may refuse it outright, taking the workspace's fence down with it.
            raise PydanticCustomError(
                "zone_crossing",
                "zone polygon crosses itself (edges {i} and {j})",
                {"i": crossing[0], "j": crossing[1]},
            )
        return value

    def _order(self) -> tuple[Any, ...]:
        # As for Event: the trailing fields only break ties between bodies published
        # under the same (revision, status, time).
        return (self.revision, self.status == "cleared", self.time, self.polygon, self.operator)

    def supersedes(self, other: Zone) -> bool:
        """Whether this replica of a zone should replace ``other``.

        Higher revision wins; on equal revision a clear beats an activation, then later
        time, then the remaining fields, so every replica keeps the same one.
        """
        return self.id == other.id and self._order() > other._order()


class ControlRequest(_Model):
    agent: AgentId
    operator: OperatorId
    """The operator who sent it; a signed request must be signed by that operator."""
    time: Timestamp
    """Operator's clock, seconds, in [0, 1e10]; within `MAX_LIVE_AGE_S` before and
    `MAX_FUTURE_SKEW_S` after the receiver's clock (`check_time`)."""
    action: Literal["resume", "hold"]


Message = CkUpdate | AgentState | Event | OperatorCommand | ControlRequest | Zone
"""Everything that travels on its own key."""
