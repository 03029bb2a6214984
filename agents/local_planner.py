"""The local planner between the ergodic plan and the vehicle: a sampled arc search.

The paper's rovers ran the ergodic plan through RT-RRT*. Ours is a deterministic search over
a fixed set of held controls (a dynamic-window search): every candidate is rolled out over
`horizon` seconds with the vehicle's limits (turn rate, braking, skid-steer mixing; speeding
up is taken as instant, the side that never travels less far than the vehicle), each
rollout is checked against the field's edges, the no-go zones and the peers, and of the
rollouts that break no constraint the one that follows the ergodic plan best is taken. A
fixed candidate set, no random numbers: the same inputs give the same command, and the cost
is bounded (about 50 rollouts of 20 steps; 0.8 ms a call with 2 peers, 1.6 ms with 11 on
the shared 2-core machine, `notes/h-ground-round3.md`).

Hard constraints, each for every rollout point and the point where the vehicle would stop if
it braked at the rollout's end (its braking distance along its heading):

* edges: the robot's body (`radius` + `margin`) stays inside [0, L1] x [0, L2];
* zones: the body stays outside every no-go polygon;
* peers: the centres stay `separation` + `margin` apart.

A constraint already broken (a robot started inside a zone's margin, a peer came too close)
may not get worse: the rollout's worst penetration must not exceed the current one, so the
robot always has a lawful move (standing still, for the static constraints) and backs out.

The priority rule (`yields_to`): of two robots, the one with the smaller id keeps its right of
way. The other yields: it keeps clear of where the first is going (its shared intended path,
and its velocity held), with an extra `yield_margin`. The one with the right of way keeps
clear of where the other is now and of where it says it goes (its path, else its velocity),
without the extra margin, and, once it has stood still for `STALL_GRACE_S`, only of where
the other is: the yielder's plan never holds it up, so the two never wait on each other.
Both prefer to pass a peer coming at them on its left (keep right), so a head-on meeting
resolves to one side, and the yielder makes the room.

Units: any one length unit (the core uses workspace units) and seconds; angles in radians,
counter-clockwise from the x axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.peer_motion import PeerMotion, guesses_all, predict_peer
from agents.planner_candidates import (
    SPEED_FRACTIONS,
    PlannerLimits,
    clip_controls,
    holonomic_candidates,
    holonomic_rollouts,
    rollout_points,
    step_times,
    unicycle_candidates,
    unicycle_rollouts,
)
from agents.planner_geometry import (
    box_gap,
    disc_clearances,
    disc_gaps,
    least_clearances,
    polygon_signed_distance,
    wall_clearance_at,
    wall_clearance_xy,
    zone_probes,
)
from agents.planner_hazards import HazardTable, first_clear
from agents.way_out import escape_direction

FloatArray = NDArray[np.float64]

__all__ = [
    "CLEAR_BUFFER",
    "NO_DISCS",
    "STALL_GRACE_S",
    "STALL_RAMP_S",
    "LocalPlan",
    "PeerMotion",
    "PlannerLimits",
    "World",
    "clip_controls",
    "plan_motion",
    "polygon_signed_distance",
    "predict_peer",
    "same_control",
    "unicycle_rollouts",
    "yields_to",
]

# Cost weights (dimensionless; each term is normalised to about 0..1).
_W_TRACK = 4.0
_W_COMMAND = 1.0
_W_SLOW = 0.4
_W_CLEAR = 0.6
_W_RIGHT = 0.3
_W_STALL = 1.5  # standing still: turn (fast) towards a way out rather than wait
_W_ESCAPE = 1.5  # standing still near a hazard: turn to face away from it
_W_UNSTICK = 3.0  # stalled: the cost of standing still once the stall is urgent
STALL_GRACE_S = 1.0  # stalled this long (s) before the planner starts pushing the robot on
STALL_RAMP_S = 1.5  # ... and this long again until the push is at full weight
_ESCAPE_RANGE = 2.0  # hazards within this many `separation` (or body) beyond their need push
CLEAR_BUFFER = 1.5  # soft clearance reaches this many `margin + radius` beyond the hard one
_APPROACH_RANGE = 4.0  # keep right when a peer is coming within this many separations


NO_DISCS: FloatArray = np.empty((0, 3))
NO_DISCS.flags.writeable = False


@dataclass(frozen=True)
class World:
    """The field [0, L1] x [0, L2], the no-go polygons ((M, 2) each), the keep-out discs
    ((D, 3): centre x, centre y, radius; the DDs') and the peers."""

    lengths: tuple[float, float]
    zones: tuple[FloatArray, ...] = ()
    peers: tuple[PeerMotion, ...] = ()
    discs: FloatArray = field(default_factory=lambda: NO_DISCS)


@dataclass(frozen=True)
class LocalPlan:
    """The chosen control (the dynamics' own: (v, omega) or (vx, vy)), its rollout (S, 2),
    whether it differs from the controller's, the worst penetration it accepts (0 when every
    constraint holds with room) and the peers this robot yielded to."""

    control: FloatArray
    path: FloatArray
    intervened: bool
    penetration: float
    yielded: tuple[str, ...] = field(default=())


def yields_to(agent: str, other: str) -> bool:
    """Whether `agent` gives way to `other`: the smaller id keeps the right of way."""
    return other < agent


def same_control(a: FloatArray, b: FloatArray) -> bool:
    """`np.allclose(a, b)` of two (2,) arrays: for finite values the same test in the same
    float64 arithmetic (|a - b| <= atol + rtol |b|), without numpy's calls."""
    x, y = a.tolist(), b.tolist()
    if not all(map(math.isfinite, x + y)):
        return bool(np.allclose(a, b))
    return all(abs(p - q) <= 1e-08 + 1e-05 * abs(q) for p, q in zip(x, y, strict=True))


def _facing_cost(
    heading: float, omega: FloatArray, way: float, limits: PlannerLimits
) -> FloatArray:
    """(C,) in [0, 1.1]: how far from facing `way` (rad) turning in place at `omega` (C,)
    leaves the robot after the horizon, a turn stopping once it faces the way (a real one
    does: the next tick's call turns no further), plus a tenth for the time it takes.
    Measured at the horizon's end with no stop, a turn at 0.6 of the rate that ended on
    the way beat the full rate: seed 8's r10 turned at 0.48 rad/s of 0.8 for 2 s."""
    error = math.atan2(math.sin(way - heading), math.cos(way - heading))
    toward = omega * error > 0.0
    rate = np.maximum(np.abs(omega), 1e-12)
    left = np.where(
        toward,
        np.maximum(0.0, abs(error) - rate * limits.horizon),
        np.abs(np.angle(np.exp(1j * (heading + omega * limits.horizon - way)))),
    )
    taken = np.where(toward, np.minimum(abs(error) / rate, limits.horizon), limits.horizon)
    return np.asarray(0.5 * (1.0 - np.cos(left)) + 0.1 * taken / limits.horizon)


def _escapes(probes: FloatArray) -> list[tuple[float, FloatArray]]:
    """Per hazard, its signed distance here and its gradient (2,) (east - west, north -
    south) from its distances at `zone_probes` (5, Z): what `escape_direction` pushes by."""
    return [
        (
            float(probes[0, index]),
            np.array([probes[1, index] - probes[2, index], probes[3, index] - probes[4, index]]),
        )
        for index in range(probes.shape[1])
    ]


def plan_motion(
    agent: str,
    state: FloatArray,
    velocity: tuple[float, float],
    desired: FloatArray,
    plan: FloatArray,
    world: World,
    limits: PlannerLimits,
    min_speed: float = 0.0,
    stalled: float = 0.0,
) -> LocalPlan:
    """The control to drive now: safe against edges, zones and peers, closest to the plan.

    agent: this robot's id (for the priority rule); state: (x, y, heading) for a unicycle
    (3,) or (x, y) for a holonomic robot (2,); velocity: its planar velocity (unit/s);
    desired: the controller's control ((v, omega) or (vx, vy)); plan: the controller's
    planned positions (H, 2), one per `limits.dt`; min_speed: the unicycle's least forward
    speed (< 0 allows reversing); stalled: how long (s) the robot has not moved while
    commanded (the caller's count). A stalled robot is pushed on: after `STALL_GRACE_S`
    standing still costs more and more, following the plan less, and a yielder's extra
    margin shrinks to nothing, so it backs away or sidesteps instead of waiting on a peer
    that may itself be waiting. Standing still near a hazard, it turns to face away from it.

    Returns the `LocalPlan`; when no candidate keeps every constraint, the one that breaks
    them least (it never makes a broken one worse if standing still does not).

    Raises ValueError for a state that is neither (2,) nor (3,), a desired control that is
    not (2,), or a plan that is not (H, 2).
    """
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    u = np.asarray(desired, dtype=np.float64).reshape(-1)
    planned = np.asarray(plan, dtype=np.float64)
    if s.shape not in ((2,), (3,)):
        raise ValueError(f"state must have shape (2,) or (3,), got {s.shape}")
    if u.shape != (2,):
        raise ValueError(f"desired control must have shape (2,), got {u.shape}")
    if planned.size and (planned.ndim != 2 or planned.shape[1] != 2):
        raise ValueError(f"plan must have shape (H, 2), got {planned.shape}")
    v_now = np.asarray(velocity, dtype=np.float64)
    unicycle = s.shape == (3,)
    urgency = min(max((stalled - STALL_GRACE_S) / STALL_RAMP_S, 0.0), 1.0)
    if unicycle:
        controls = unicycle_candidates(u, limits, min_speed)
        forward = float(v_now @ np.array([math.cos(s[2]), math.sin(s[2])]))
        points, speeds, headings = rollout_points(s, forward, controls, limits)
    else:
        controls = holonomic_candidates(u, limits)
        moved, speeds, headings = holonomic_rollouts(s, v_now, controls, limits)
        points = np.empty((2, len(controls), limits.steps + 1))
        points[:, :, :-1] = moved.transpose(2, 0, 1)
    count, steps = speeds.shape
    # Where each rollout would come to rest if it braked at its end: the checked points
    # (2, C, S + 1), x then y (the same numbers, fewer and faster numpy calls).
    brake = speeds[:, -1] ** 2 / (2.0 * limits.decel)
    toward = np.empty((2, count))
    np.cos(headings[:, -1], out=toward[0])
    np.sin(headings[:, -1], out=toward[1])
    toward *= brake
    toward *= np.sign(speeds[:, -1])
    np.add(points[:, :, steps - 1], toward, out=points[:, :, steps])
    cx, cy = points[0], points[1]
    x0, y0 = float(s[0]), float(s[1])

    body = limits.radius + limits.margin
    soft_room = CLEAR_BUFFER * max(body, 1e-9)
    # Each hazard's least clearance along each rollout (C, Q), its clearance now (Q,), the
    # clearance it needs (Q,): edges, zones near, where the peers would stop, where they say
    # they go; columns of one table (`HazardTable`). Every test and sum below is monotone
    # in a clearance, so the least one along the rollout decides it, exactly.
    columns: list[FloatArray] = [np.min(wall_clearance_xy(cx, cy, world.lengths), axis=1)[:, None]]
    now_parts: list[FloatArray] = [wall_clearance_at(s, world.lengths)]
    groups = [(0, 1)]
    reach = limits.speed * limits.horizon + max(0.0, float(brake.max()))
    near = [zone for zone in world.zones if box_gap(s[0:2], zone) <= reach + body + soft_room]
    zone_escapes: list[tuple[float, FloatArray]] = []
    discs = world.discs
    if len(discs):
        discs = discs[disc_gaps(s[0:2], discs) <= reach + body + soft_room]
    if near or len(discs):
        # Each rollout's least clearance to each zone and disc near (C,), and here and the
        # gradient's probes exactly (5,): polygons one at a time, discs all at once.
        here_probes = zone_probes(s[0:2], world.lengths)
        beyond = body + soft_room
        if near:
            per_zone = [least_clearances(cx, cy, z, beyond, here_probes) for z in near]
            probes = np.stack([at_probes for _, at_probes in per_zone], axis=1)  # (5, Z)
            zone_escapes += _escapes(probes)
            columns.append(np.stack([least for least, _ in per_zone], axis=1))
            now_parts.append(probes[0])
        if len(discs):
            least, probes = disc_clearances(cx, cy, discs, beyond, here_probes)  # (C, D), (5, D)
            zone_escapes += _escapes(probes)
            columns.append(least)
            now_parts.append(probes[0])
    keep_outs = len(near) + len(discs)
    if keep_outs:
        groups.append((1, 1 + keep_outs))
    statics = 1 + keep_outs  # edges, zones, discs first; the peers' columns (if any) after them

    times = step_times(steps, limits.dt)
    # How far from here any checked point lies: bounds which peers' guesses can matter.
    offsets = points - s[0:2, None, None]
    offsets *= offsets
    spread = math.sqrt(float(np.max(np.add(offsets[0], offsets[1], out=offsets[0]))))
    yielded: list[str] = []
    pushers: list[tuple[FloatArray, float]] = []
    gaps: list[float] = []
    needs: list[float] = []
    approach = 0.0
    escape_reach = _ESCAPE_RANGE * max(limits.separation, body, 1e-9)
    approach_range = _APPROACH_RANGE * max(limits.separation, 1e-9)
    vx_now, vy_now = (float(v) for v in v_now)
    # First the cheap filters (plain floats), then every guess of the peers that pass, at once.
    close: list[tuple[PeerMotion, float, float, bool]] = []  # peer, gap now, need, yields
    horizon, separation, twice_reach = limits.horizon, limits.separation, 2.0 * reach
    base_need = limits.separation + limits.margin
    yield_need = limits.yield_margin * (1.0 - urgency)
    for peer in world.peers:
        # Where the peer is now: its last state moved on by its velocity for the state's age.
        (x, y), (vx, vy), age = peer.position, peer.velocity, peer.age
        px = x + age * vx
        py = y + age * vy
        gap_now = math.hypot(px - x0, py - y0)
        peer_speed = math.hypot(vx, vy)
        if gap_now > twice_reach + peer_speed * (horizon + age) + separation:
            continue
        give_way = yields_to(agent, peer.agent)
        required = base_need
        if give_way:
            required += yield_need
            yielded.append(peer.agent)
        if gap_now - required >= escape_reach and gap_now >= approach_range:
            # How far any guess of this peer can be from where it is now: its velocity
            # held, or any point of its path (the farthest vertex bounds every point).
            peer_reach = peer_speed * (horizon + age)
            far = gap_now - peer_reach >= spread + required + soft_room
            if far and peer.path is not None and len(peer.path) >= 2:
                off = peer.path - np.array([px, py])
                peer_reach = max(
                    peer_reach, math.sqrt(float(np.einsum("ij,ij->i", off, off).max()))
                )
                far = gap_now - peer_reach >= spread + required + soft_room
            if far:
                # Out of reach of every rollout, of the way out and of the keep-right rule.
                continue
        close.append((peer, gap_now, required, give_way))
        # The way out keeps clear of where the peer will be a horizon on: a half turn in
        # place takes ~4 s, and a way out from where the peers are swings while the robot
        # turns to it (seed 6's r09 turned 3.8 rad, notes/h-stand/README.md).
        ahead_x, ahead_y = px + limits.horizon * vx, py + limits.horizon * vy
        pushers.append((np.array([ahead_x, ahead_y]), required))
        if gap_now < approach_range:
            # Coming at us, within range: prefer turning right (negative omega).
            closing = (px - x0) * (vx - vx_now) + (py - y0) * (vy - vy_now)
            if closing < 0.0:
                approach = 1.0
    firm_count = 0
    ahead: FloatArray | None = None  # the peers' guesses kept (2, P, S + 1), if any
    if close:
        # The yielder keeps clear of where the peer says it goes, where its velocity takes it
        # (a path can be half a second old) and where it is. The one with the right of way
        # keeps clear of where the peer is and, until it has stood for `STALL_GRACE_S`,
        # of where the peer says it goes: the yielder makes the room (its extra margin), and
        # a robot with the right of way held up by a yielder's plan never waits on it.
        # Every guess is a row of one pool: braking, velocity held, along the path.
        pool = guesses_all([c[0] for c in close], times, limits.decel)  # (2, 3 P, S)
        peers_close = len(close)
        rows: list[int] = []
        firm: list[bool] = []  # the guess is where the peer would stop (not where it says)
        for index, (_, _, _, give_way) in enumerate(close):
            rows.append(index)
            firm.append(True)
            if give_way:
                rows += [2 * peers_close + index, peers_close + index]
                firm += [False, False]
            elif stalled < STALL_GRACE_S:
                rows.append(2 * peers_close + index)
                firm.append(False)
        # A guess that stays farther than every checked point can reach plus its hard and
        # soft clearance adds nothing to any rollout's penetration or closeness.
        off = pool[:, rows] - s[0:2, None, None]
        off *= off
        nearest = np.add(off[0], off[1], out=off[0]).min(axis=1).tolist()
        kept: tuple[list[int], list[int]] = ([], [])  # the rows where peers stop, the others
        for guess, is_firm in enumerate(firm):
            _, gap_now, required, _ = close[rows[guess] % peers_close]
            bound = spread + required + soft_room
            if gap_now >= bound and nearest[guess] >= bound**2:
                continue
            kept[0 if is_firm else 1].append(guess)
        order = kept[0] + kept[1]
        for guess in order:
            _, gap_now, required, _ = close[rows[guess] % peers_close]
            gaps.append(gap_now)
            needs.append(required)
        if order:
            # Every rollout point against the peer then, and where the rollout would come
            # to rest against where the peer is at the horizon: a robot that cannot stop
            # short of a peer by the next tick has no lawful move left then.
            picked = [rows[g] for g in order]
            ahead = pool[:, picked][:, :, [*range(steps), steps - 1]]  # (2, P, S + 1)
            now_parts.append(np.array(gaps))
            firm_count = len(kept[0])
            # Where the peers would stop first, where they say they go after: when nothing
            # is lawful, a robot breaks a peer's plan before it breaks the room to stop.
            for low, high in ((0, firm_count), (firm_count, len(order))):
                if high > low:
                    groups.append((statics + low, statics + high))
    needed = np.array([body] * statics + needs)
    now = np.concatenate(now_parts) if len(now_parts) > 1 else now_parts[0]

    # Fast path: the controller's own control clear of every hazard with room to spare (no
    # soft term, so no hard one either) is driven as is; the other candidates' sums would
    # not change that (the choice below), so they are not made (nor their clearances).
    first = [column[0] for column in columns]
    if ahead is not None:
        apart = points[:, 0, None, :] - ahead  # (2, P, S + 1)
        apart *= apart
        first.append(np.sqrt(np.min(np.add(apart[0], apart[1], out=apart[0]), axis=1)))
    if first_clear(first, needed.tolist(), soft_room):
        chosen = controls[0].copy()
        return LocalPlan(
            control=chosen,
            path=points[:, 0, :steps].T.copy(),
            intervened=not same_control(chosen, u),
            penetration=max(0.0, float(np.max(needed - now))),
            yielded=tuple(sorted(yielded)),
        )

    if ahead is not None:
        apart = points[:, :, None, :] - ahead[:, None, :, :]  # (2, C, P, S + 1)
        apart *= apart
        columns.append(np.sqrt(np.min(np.add(apart[0], apart[1], out=apart[0]), axis=2)))
    table = HazardTable(
        closest=np.concatenate(columns, axis=1) if len(columns) > 1 else columns[0],
        now=now,
        needed=needed,
        groups=tuple(groups),
        statics=statics,
        firm=statics + firm_count,
    )
    positions = points[:, :, :steps].transpose(1, 2, 0).copy()  # (C, S, 2)
    sums = table.penetrations(soft_room)
    penetration, fixed, firm_pen = sums.penetration, sums.fixed, sums.firm
    closeness, current = sums.closeness, sums.current

    # -- cost: follow the plan (less and less while stalled) ------------------------------
    escape = escape_direction(
        s[0:2],
        world.lengths,
        body,
        zone_escapes,
        pushers,
        escape_reach,
    )
    escape_norm = float(np.linalg.norm(escape))
    way_out = escape / escape_norm if escape_norm > 1e-9 else np.zeros(2)
    cost = np.zeros(count)
    if planned.size:
        n = min(len(planned), steps)
        scale = max(limits.speed * limits.dt * n, 1e-12)
        # x and y apart (the same numbers: a sum of two terms has one order).
        error = points[:, :, :n] - planned[:n].T[:, None, :]  # (2, C, n)
        error *= error
        track = np.mean(np.add(error[0], error[1], out=error[0]), axis=1) / scale**2
        cost += _W_TRACK * (1.0 - 0.75 * urgency) * track
    if unicycle:
        still = np.abs(controls[:, 0]) < 1e-9
        escaping = still & (escape_norm > 1e-9)
        cost += _W_COMMAND * (
            ((controls[:, 0] - u[0]) / limits.speed) ** 2
            + 0.2 * ~escaping * ((controls[:, 1] - u[1]) / limits.turn_rate) ** 2
        )
        cost += _W_SLOW * (1.0 - np.clip(controls[:, 0], 0.0, None) / limits.speed)
        # Keep right is for passing: a robot standing still turns the short way to its way
        # out (seed 8's r07 turned the long way round a corner, notes/h-stall-round5.md).
        cost += _W_RIGHT * approach * ~still * controls[:, 1] / limits.turn_rate
        if escape_norm > 1e-9:
            # Standing still by a hazard: face the way out (a steady choice, not the
            # controller's turn, which flips as the heading sweeps past its goal).
            cost += (
                _W_ESCAPE
                * still
                * _facing_cost(
                    float(s[2]), controls[:, 1], math.atan2(way_out[1], way_out[0]), limits
                )
            )
        else:
            cost += _W_STALL * still * (1.0 - np.abs(controls[:, 1]) / limits.turn_rate)
    else:
        still = np.linalg.norm(controls, axis=1) < 1e-9
        cost += _W_COMMAND * np.sum((controls - u) ** 2, axis=1) / limits.speed**2
        cost += _W_SLOW * (1.0 - np.linalg.norm(controls, axis=1) / limits.speed)
        if np.any(approach):
            # Keep right: a sideways component to the right of the own velocity.
            ahead = v_now / max(float(np.linalg.norm(v_now)), 1e-12)
            right = np.array([ahead[1], -ahead[0]])
            cost -= _W_RIGHT * (controls @ right) / limits.speed
    cost += _W_CLEAR * closeness
    if urgency > 0.0:
        # Stalled: standing still costs more, and moving out of the jam earns.
        progress = (positions[:, -1] - s[None, 0:2]) @ way_out / (limits.speed * limits.horizon)
        cost += urgency * (_W_UNSTICK * still - _W_ESCAPE * progress)

    lawful = penetration <= 0.0
    if lawful[0] and closeness[0] <= 0.0:
        # The controller's own control keeps clear of everything with room: drive it as is.
        best = 0
    elif np.any(lawful):
        best = int(np.argmin(np.where(lawful, cost, np.inf)))
    else:
        # Edges and zones before peers: with room to stop, the static hazards always leave a
        # lawful choice, so a crowd never pushes a robot into a zone or over the edge. Then
        # brake to a crawl: no speeding up (every peer keeps clear of where this robot stops
        # braking from the speed it shared: two robots sped up into each other, seed 8,
        # 97.4 s, notes/h-jam-round4.md), and no holding speed either: the least-breaking
        # full-speed arc is least only against guesses that already failed (seed 8 with
        # zones, 11.1 s: r10 kept 1.5 m/s past r03 to 0.934 m, notes/h-sep2/README.md).
        # A crawl (the grid's least speed) stays free: a robot standing still can creep out.
        crawl = SPEED_FRACTIONS[-2] * limits.speed
        if unicycle:
            faster = np.abs(controls[:, 0]) > crawl + 1e-9
        else:
            faster = np.linalg.norm(controls, axis=1) > crawl + 1e-9
        best = int(np.lexsort((cost, penetration, firm_pen, faster, fixed))[0])
    chosen = controls[best].copy()
    return LocalPlan(
        control=chosen,
        path=positions[best].copy(),
        intervened=best != 0 or not same_control(chosen, u),
        penetration=float(current + penetration[best]),
        yielded=tuple(sorted(yielded)),
    )
