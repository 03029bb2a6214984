"""The local planner's shortcut in the open: `plan_motion`'s answer without its search.

`agents.local_planner.plan_motion` rolls out about 50 candidate controls against the
field's edges, the zones and every peer's guessed motion, and drives the controller's own
control as it is when that one keeps every hard and soft clearance with room (its "clear"
case, most ticks). `plan_in_the_open` decides that case from the controller's rollout
alone, with bounds that only ever say "not sure" (None) and never a wrong "clear":

* edges: the controller's rollout (and where it would rest braking at its end) keeps the
  body plus the soft room inside the field;
* zones and keep-out discs: none is within the planner's reach of here (a zone's
  bounding box, a disc's circle);
* peers: each peer the planner would look at (its first filter, decided exactly or
  "not sure") lies, with every guess it can make of that peer (braking, velocity held,
  along its path: all within the peer's reach of where it is now), farther from every
  point of the rollout than its clearance plus the soft room.

When it answers, the answer is the one `plan_motion` returns, bit for bit (the same
operations on the same numbers for the rollout, the same first filter for the peers it
yields to); `tests/agents/test_planner_open.py` compares both on thousands of random worlds.
Only unicycles (state (3,)); None for a holonomic state. Pure numpy, no clock.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.local_planner import (
    CLEAR_BUFFER,
    STALL_GRACE_S,
    STALL_RAMP_S,
    LocalPlan,
    PeerMotion,
    PlannerLimits,
    World,
    clip_controls,
    unicycle_rollouts,
    yields_to,
)
from agents.peer_motion import along_paths
from agents.planner_geometry import disc_gaps, wall_clearance

FloatArray = NDArray[np.float64]

__all__ = ["plan_in_the_open", "zone_boxes"]

# Relative slack of every bound: the bounds' own rounding never decides a case.
_SLACK = 1e-9


def _own_control(desired: FloatArray, limits: PlannerLimits, min_speed: float) -> FloatArray:
    """(1, 2): the controller's control as the planner's first candidate (clipped, mixed)."""
    control = desired[None, :2].copy()
    clip_controls(control, limits, min_speed)
    return control


def zone_boxes(zones: tuple[FloatArray, ...]) -> FloatArray:
    """(Z, 4) low x, low y, high x, high y of each zone."""
    if not zones:
        return np.zeros((0, 4))
    return np.array([(*np.min(z, axis=0), *np.max(z, axis=0)) for z in zones], dtype=np.float64)


def _allclose(a: FloatArray, b: FloatArray) -> bool:
    """`np.allclose(a, b)` of two (2,) arrays: for finite values the same test in the same
    float64 arithmetic (|a - b| <= atol + rtol |b|), without numpy's calls."""
    x, y = a.tolist(), b.tolist()
    if not all(map(math.isfinite, x + y)):
        return bool(np.allclose(a, b))
    return all(abs(p - q) <= 1e-08 + 1e-05 * abs(q) for p, q in zip(x, y, strict=True))


def _has_path(peer: PeerMotion) -> bool:
    return peer.path is not None and len(peer.path) >= 2


def _clear_of_guesses(
    checked: FloatArray,
    close: list[tuple[PeerMotion, float, bool]],
    limits: PlannerLimits,
    stalled: float,
    soft_room: float,
    x0: float,
    y0: float,
) -> bool:
    """Whether the rollout's points (S + 1, 2) keep every guess the planner makes of the
    `close` peers (peer, clearance, yields) at the same time (the rest point against the
    last) farther than the clearance plus the soft room, with room for rounding.

    The guesses where a peer stops and where its velocity holds are recomputed here, not
    bit for bit but well within the slack; the path's are the planner's own
    (`along_paths`), made only when the others are clear."""
    times = limits.dt * np.arange(1, limits.steps + 1, dtype=np.float64)
    times1 = np.append(times, times[-1])  # the rest point against the horizon's guess
    peers = [c[0] for c in close]
    rows = np.array(
        [(*p.position, *p.velocity, p.age, c[1], c[2]) for p, c in zip(peers, close, strict=True)]
    )
    velocity = rows[:, 2:4]
    where = rows[:, 0:2] + rows[:, 4:5] * velocity
    speed = np.sqrt(np.einsum("pj,pj->p", velocity, velocity))
    unit = velocity / np.where(speed > 0.0, speed, 1.0)[:, None]
    ts = np.minimum(times1[None, :], (speed / limits.decel)[:, None])
    travelled = speed[:, None] * ts - 0.5 * limits.decel * ts * ts  # (P, S + 1)
    braking = where[:, None, :] + travelled[:, :, None] * unit[:, None, :]
    held = where[:, None, :] + times1[None, :, None] * velocity[:, None, :]
    slack = 1e-12 * (1.0 + abs(x0) + abs(y0))
    need = (rows[:, 5] + soft_room) * (1.0 + _SLACK) + slack  # (P,)
    yielding = rows[:, 6] > 0.0
    delta = checked[None, None, :, :] - np.stack([braking, held])  # (2, P, S + 1, 2)
    apart = np.sqrt(np.einsum("gpsj,gpsj->gps", delta, delta)).min(axis=2)  # (2, P)
    # Held: the yielder's guess, and a planned guess without a path (or with one too old).
    held_counts = yielding | (stalled < STALL_GRACE_S)
    if not (
        bool(np.all(apart[0] >= need)) and bool(np.all(apart[1][held_counts] >= need[held_counts]))
    ):
        return False
    wanted = [i for i, c in enumerate(close) if c[2] or stalled < STALL_GRACE_S]
    pathed = [i for i in wanted if _has_path(peers[i])]
    if not pathed:
        return True  # without a path a peer's planned guess is its velocity held
    # Held for the peers whose paths are too old: the velocity held once more.
    along = np.stack(along_paths([peers[i] for i in pathed], times, held[pathed, :-1]))
    ahead = np.concatenate([along, along[:, -1:]], axis=1)
    delta = checked[None, :, :] - ahead
    apart_path = np.sqrt(np.einsum("psj,psj->ps", delta, delta)).min(axis=1)
    return bool(np.all(apart_path >= need[pathed]))


def plan_in_the_open(
    agent: str,
    state: FloatArray,
    velocity: tuple[float, float],
    desired: FloatArray,
    plan: FloatArray,
    world: World,
    limits: PlannerLimits,
    min_speed: float = 0.0,
    stalled: float = 0.0,
    boxes: FloatArray | None = None,
) -> LocalPlan | None:
    """`plan_motion`'s answer when the controller's own control is clear, else None.

    The arguments are `plan_motion`'s (see there); `boxes` (Z, 4): the zones'
    bounding boxes when the caller keeps them (`zone_boxes(world.zones)` otherwise).
    None: not sure, call `plan_motion` (which also raises for inputs of the wrong shape).
    """
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    u = np.asarray(desired, dtype=np.float64).reshape(-1)
    planned = np.asarray(plan)
    if s.shape != (3,) or u.shape != (2,):
        return None
    if planned.size and (planned.ndim != 2 or planned.shape[1] != 2):
        return None  # `plan_motion` raises (the clear case drives the control whatever the plan)
    v_now = np.asarray(velocity, dtype=np.float64)
    if v_now.shape != (2,):
        return None
    urgency = min(max((stalled - STALL_GRACE_S) / STALL_RAMP_S, 0.0), 1.0)
    control = _own_control(u, limits, min_speed)
    forward = float(v_now @ np.array([math.cos(s[2]), math.sin(s[2])]))
    positions, speeds, headings = unicycle_rollouts(s, forward, control, limits)
    brake = speeds[:, -1] ** 2 / (2.0 * limits.decel)
    rest = positions[:, -1] + brake[:, None] * np.stack(
        [np.cos(headings[:, -1]), np.sin(headings[:, -1])], axis=-1
    ) * np.sign(speeds[:, -1:])
    checked = np.concatenate([positions[0], rest], axis=0)  # (S + 1, 2)
    if not np.isfinite(checked).all():
        return None

    body = limits.radius + limits.margin
    soft_room = CLEAR_BUFFER * max(body, 1e-9)
    # Edges: the planner's clear test, with room for rounding.
    walls = wall_clearance(checked, world.lengths)
    if not bool(np.all(1.0 - (walls - body) / soft_room <= -_SLACK)):
        return None

    # The planner's reach: its fastest candidate's travel and braking. The candidate at the
    # top speed straight ahead ends at least that fast; none ends faster than the fastest of
    # the top speed, the least speed and the speed now.
    fastest = max(limits.speed, abs(min_speed), abs(forward))
    brake_low = limits.speed * limits.speed / (2.0 * limits.decel)
    brake_high = fastest * fastest / (2.0 * limits.decel)
    reach_low = limits.speed * limits.horizon + brake_low
    reach_high = limits.speed * limits.horizon + brake_high
    x0, y0 = float(s[0]), float(s[1])
    if world.zones:
        if boxes is None:
            boxes = zone_boxes(world.zones)
        dx = np.maximum(0.0, np.maximum(boxes[:, 0] - x0, x0 - boxes[:, 2]))
        dy = np.maximum(0.0, np.maximum(boxes[:, 1] - y0, y0 - boxes[:, 3]))
        gap = np.sqrt(dx * dx + dy * dy)
        if bool(np.any(gap <= (reach_high + body + soft_room) * (1.0 + _SLACK) + 1e-12)):
            return None  # a zone the planner checks (or might)

    if len(world.discs):
        gap = disc_gaps(s[0:2], world.discs)
        if bool(np.any(gap <= (reach_high + body + soft_room) * (1.0 + _SLACK) + 1e-12)):
            return None  # a keep-out disc the planner checks (or might)

    # Peers: the planner's first filter exactly (who is yielded to), then the bounds.
    yielded: list[str] = []
    near: list[tuple[PeerMotion, float, bool]] = []  # peer, clearance, yields
    for peer in world.peers:
        px = peer.position[0] + peer.age * peer.velocity[0]
        py = peer.position[1] + peer.age * peer.velocity[1]
        gap_now = math.hypot(px - x0, py - y0)
        peer_speed = math.hypot(*peer.velocity)
        spare = peer_speed * (limits.horizon + peer.age) + limits.separation
        low = 2.0 * reach_low + spare
        high = 2.0 * reach_high + spare
        if gap_now > high * (1.0 + _SLACK) + 1e-12:
            continue
        if not gap_now <= low * (1.0 - _SLACK) - 1e-12:
            return None  # the filter's reach decides: not sure
        required = limits.separation + limits.margin
        give_way = yields_to(agent, peer.agent)
        if give_way:
            required += limits.yield_margin * (1.0 - urgency)
            yielded.append(peer.agent)
        if not gap_now >= required * (1.0 + _SLACK) + 1e-12:
            return None  # broken now: counts in the penetration
        near.append((peer, required, give_way))
    if near and not _clear_of_guesses(checked, near, limits, stalled, soft_room, x0, y0):
        return None

    here = s[None, 0:2]
    current = max(
        0.0, float(np.maximum(0.0, np.array([body]) - wall_clearance(here, world.lengths)).max())
    )
    chosen = control[0].copy()
    return LocalPlan(
        control=chosen,
        path=positions[0].copy(),
        intervened=not _allclose(chosen, u),
        penetration=current,
        yielded=tuple(sorted(yielded)),
    )
