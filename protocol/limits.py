"""Physical bounds on every message field, and the checks a model cannot make alone.

Positions are in workspace units (the longer side of the workspace is 1, see
``protocol.models``), so the bounds below mean the same thing on a 50 m bench and a 2 km
field. A bound a single message can be checked against is enforced by the models
themselves (pydantic rejects the message at decode). A bound that needs more than the
message, the previous revision of the same event, the receiver's clock, the peer's
liveliness, is a pure function here that the receiving core calls; each returns ``None``
when the value is admissible or a short reason code (``str``) naming what was wrong, so
the caller can count and log a specific rejection.

Reason codes returned by the functions of this module:

- ``"stale"``: a revision or sequence number that does not advance.
- ``"revision_jump"``: a revision that advances by more than `MAX_REVISION_STEP`.
- ``"seq_jump"``: a sequence number that advances by more than `MAX_SEQ_STEP`.
- ``"time_future"``: a message stamped more than the allowed skew ahead of the receiver.
- ``"time_past"``: a live message stamped further in the past than its window allows.
- ``"ck_weight"``: c_k statistics weighing more seconds than the peer can have covered.
- ``"ck_coefficients"``: a c_k coefficient outside the bound of the basis functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# --------------------------------------------------------------------------- geometry

WORKSPACE_SIZE = 1.0
"""The workspace's longer side, in workspace units (by definition of the units)."""

GRID_CELL = 1.0 / 100
"""One cell of the shared region raster (`agents.targets.DEFAULT_RESOLUTION` = 100 cells
along the longer side), in workspace units."""

POSITION_TOLERANCE = 1e-6
"""How far outside ``[0, 1] x [0, 1]`` an event position or a region point may lie (units):
rounding of a metre-to-unit conversion, not a real offset. The receiver also checks
against its own, possibly shorter, workspace (``Workspace.contains``)."""

STATE_POSITION_MARGIN = 1.0
"""An agent's reported position may lie up to one workspace size outside the workspace
(a robot can drive past the fence); further is not a robot of this swarm."""

MIN_SD = GRID_CELL / 10
"""Smallest standard deviation of an event's Gaussian: a tenth of a raster cell (units)."""

MAX_SD = WORKSPACE_SIZE
"""Largest standard deviation of an event's Gaussian: the workspace size (units)."""

MIN_VARIANCE = MIN_SD**2
"""Smallest admitted variance, ``MIN_SD**2`` = 1e-6 units squared."""

MAX_VARIANCE = MAX_SD**2
"""Largest admitted variance, ``MAX_SD**2`` = 1 unit squared."""

# --------------------------------------------------------------------------- weights

MIN_WEIGHT = 1e-3
"""Smallest relative weight of an event or a command's regions."""

MAX_WEIGHT = 1e3
"""Largest relative weight of an event or a command's regions: within a group, one term
counts at most 1e6 times another, and no sum of weights can overflow."""

MAX_CK_WEIGHT_S = 1e7
"""Largest weight (seconds of trajectory) a c_k update may claim: about 116 days."""

# --------------------------------------------------------------------------- counters, times

MAX_REVISION = 2**53 - 1
"""Largest revision or sequence number: exact in a double, so JSON peers agree on it."""

MAX_REVISION_STEP = 1_000_000
"""Largest step from the revision a receiver holds for the same event or operator
command to the next one it admits (and the largest revision of an item it has never
seen). Tools bump revisions by one per change."""

MAX_SEQ_STEP = 1_000_000
"""Largest step of an agent's c_k or state sequence number from the one last admitted
(a 10 Hz publisher takes more than a day to make that many)."""

MIN_TIME_S = 0.0
"""Earliest message time: the Unix epoch (or the start of a simulation's clock)."""

MAX_TIME_S = 1e10
"""Latest message time, seconds: the year 2286."""

MAX_FUTURE_SKEW_S = 30.0
"""How far ahead of the receiver's clock a message may be stamped (clock skew between
robots and operators' machines)."""

MAX_LIVE_AGE_S = 60.0
"""How far in the past a live message (c_k, state, control request) may be stamped.
Events and commands have no past window: a late joiner must learn old ones."""

MAX_SPEED = 100.0
"""Largest reported speed, workspace units per second."""

MAX_HEADING = 64 * math.pi
"""Largest magnitude of a reported heading (radians; producers need not wrap it)."""

MAX_METRIC = 1e12
"""Largest reported ergodic metric."""

MAX_RATE_HZ = 1e4
"""Largest reported loop rate."""

MAX_DURATION_MS = 1e9
"""Largest reported loop timing (jitter, last tick), milliseconds."""


# --------------------------------------------------------------------------- checks


def check_revision(previous: int | None, new: int) -> str | None:
    """Whether `new` may follow `previous`, the revision held for the same item.

    `previous` is None for an item the receiver has never seen. Equal revisions are
    not "stale" here (the models' ``supersedes`` breaks ties deterministically); only a
    lower one is. Returns None or "stale" / "revision_jump".
    """
    if previous is None:
        return "revision_jump" if new > MAX_REVISION_STEP else None
    if new < previous:
        return "stale"
    if new - previous > MAX_REVISION_STEP:
        return "revision_jump"
    return None


def check_seq(previous: int | None, new: int) -> str | None:
    """Whether an agent's sequence number `new` may follow `previous` (None: first one).

    A first sequence number may be anything in the model's range (the agent may have
    been running long before we met it). Returns None or "stale" / "seq_jump".
    """
    if previous is None:
        return None
    if new <= previous:
        return "stale"
    if new - previous > MAX_SEQ_STEP:
        return "seq_jump"
    return None


def check_time(
    message_time: float,
    now: float,
    *,
    max_age: float | None = None,
    max_skew: float = MAX_FUTURE_SKEW_S,
) -> str | None:
    """Whether a message stamped `message_time` is plausible at the receiver's `now`.

    Both in seconds on the same (wall) clock. `max_age` None means no past window (events,
    commands); pass `MAX_LIVE_AGE_S` for c_k, state and control requests. Returns None or
    "time_future" / "time_past".
    """
    if message_time > now + max_skew:
        return "time_future"
    if max_age is not None and message_time < now - max_age:
        return "time_past"
    return None


def max_statistics_weight(memory: float | None) -> float:
    """The largest weight (seconds) a peer's c_k statistics can honestly carry.

    With forgetting (`memory` seconds, every agent of a swarm runs the swarm's config) the
    weight saturates at about the memory; without, at the longest mission we accept (a
    week). Never more than `MAX_CK_WEIGHT_S`.
    """
    if memory is None or not math.isfinite(memory):
        return min(7 * 24 * 3600.0, MAX_CK_WEIGHT_S)
    return min(1.5 * max(memory, 0.0) + 10.0, MAX_CK_WEIGHT_S)


def check_ck_weight(weight: float, alive_for: float, *, slack: float = 1.0) -> str | None:
    """Whether c_k statistics of `weight` seconds can come from a peer alive `alive_for` s.

    `alive_for` is how long the receiver has known the peer alive under that identity
    (seconds); `slack` allows for the peer having started before the receiver saw it
    (seconds, default one). Returns None or "ck_weight".
    """
    if weight > max(alive_for, 0.0) + slack:
        return "ck_weight"
    return None


def max_coefficient(lengths: tuple[float, float]) -> float:
    """Bound on |c_k| and |phi_k| for the cosine basis on ``[0, L1] x [0, L2]``.

    c_k is a time average of F_k = prod_i cos(k_i pi x_i / L_i) / h_k, and the smallest
    normalizer is h_k = sqrt(L1 L2) / 2 (both k_i > 0), so |c_k| <= 2 / sqrt(L1 L2).

    Raises:
        ValueError: if a length is not a positive finite number.
    """
    l1, l2 = lengths
    if not (math.isfinite(l1) and math.isfinite(l2) and l1 > 0 and l2 > 0):
        raise ValueError(f"lengths must be positive finite numbers, got {lengths!r}")
    return 2.0 / math.sqrt(l1 * l2)


def check_ck_coefficients(
    coefficients: Sequence[float], lengths: tuple[float, float], *, rtol: float = 1e-6
) -> str | None:
    """Whether every coefficient lies within `max_coefficient(lengths)` (relative `rtol`,
    for float32 rounding). Returns None or "ck_coefficients"."""
    bound = max_coefficient(lengths) * (1.0 + rtol)
    if any(not abs(c) <= bound for c in coefficients):
        return "ck_coefficients"
    return None


def clamp_state_position(position: tuple[float, float]) -> tuple[float, float]:
    """An agent's own position clamped into what `AgentState.position` admits, so a
    GPS glitch far outside the workspace cannot make its own state unsendable (units)."""
    lo, hi = -STATE_POSITION_MARGIN, WORKSPACE_SIZE + STATE_POSITION_MARGIN
    return (min(max(position[0], lo), hi), min(max(position[1], lo), hi))
