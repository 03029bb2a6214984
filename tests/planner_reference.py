"""A frozen copy of round 5's `plan_motion` (commit 2898712) and the helpers it ran on: the
reference the faster planner is compared with (tests/agents/test_planner_open.py). Test code
only. `_facing_cost` and `escape_direction` are the live ones (another helper's part:
both planners share them), as are the dataclasses. Two deliberate changes since, mirrored
from the live planner: a peer's path goes on past its end as its last step did (#16,
`along_paths`); with nothing lawful a robot brakes to a crawl, never holds its speed (#16,
the `faster` key of the last choice).
"""

from __future__ import annotations

import functools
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
    _facing_cost,
    yields_to,
)
from agents.way_out import escape_direction

FloatArray = NDArray[np.float64]

# Candidate grid: speeds as fractions of the top speed, turn rates as fractions of the limit.
_SPEED_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.0)
_TURN_FRACTIONS = (-1.0, -0.6, -0.3, -0.1, 0.0, 0.1, 0.3, 0.6, 1.0)
_DIRECTIONS = 16  # holonomic candidates: headings around the circle
# Cost weights (dimensionless; each term is normalised to about 0..1).
_W_TRACK = 4.0
_W_COMMAND = 1.0
_W_SLOW = 0.4
_W_CLEAR = 0.6
_W_RIGHT = 0.3
_W_STALL = 1.5  # standing still: turn (fast) towards a way out rather than wait
_W_ESCAPE = 1.5  # standing still near a hazard: turn to face away from it
_W_UNSTICK = 3.0  # stalled: the cost of standing still once the stall is urgent
_ESCAPE_RANGE = 2.0  # hazards within this many `separation` (or body) beyond their need push
_APPROACH_RANGE = 4.0  # keep right when a peer is coming within this many separations


@functools.lru_cache(maxsize=16)
def _unicycle_grid(speed: float, turn_rate: float, min_speed: float) -> FloatArray:
    """(1 + G, 2): a free first row (the controller's own control), then the grid."""
    speeds = [f * speed for f in _SPEED_FRACTIONS]
    if min_speed < 0.0:
        speeds.append(max(min_speed, -0.5 * speed))
    grid = [(v, f * turn_rate) for v in speeds for f in _TURN_FRACTIONS]
    out = np.array([(0.0, 0.0), *grid], dtype=np.float64)
    out.flags.writeable = False
    return out


def clip_controls(controls: FloatArray, limits: PlannerLimits, min_speed: float) -> None:
    """Clip held controls (C, 2) (v, omega) to the vehicle's limits, in place: speed in
    [min_speed, speed], turn within the turn rate, and with skid steer a turn takes speed
    away (the motors' shared output: scale the speed, keep the turn)."""
    controls[:, 0] = np.clip(controls[:, 0], min_speed, limits.speed)
    controls[:, 1] = np.clip(controls[:, 1], -limits.turn_rate, limits.turn_rate)
    if limits.skid_steer:
        room = np.maximum(0.0, 1.0 - np.abs(controls[:, 1]) / limits.turn_rate)
        controls[:, 0] = np.sign(controls[:, 0]) * np.minimum(
            np.abs(controls[:, 0]), room * limits.speed
        )


def _unicycle_candidates(
    desired: FloatArray, limits: PlannerLimits, min_speed: float
) -> FloatArray:
    """(C, 2) held controls (v, omega): a grid, the controller's own, and standing still."""
    controls = _unicycle_grid(limits.speed, limits.turn_rate, min_speed).copy()
    controls[0] = desired[:2]
    clip_controls(controls, limits, min_speed)
    return controls


def unicycle_rollouts(
    state: FloatArray, speed_now: float, controls: FloatArray, limits: PlannerLimits
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions (C, S, 2), speeds (C, S) and headings (C, S) of held (v, omega) controls:
    a higher speed at once, a lower one at the braking limit."""
    steps, dt = limits.steps, limits.dt
    k = np.arange(1, steps + 1, dtype=np.float64)
    target = controls[:, 0:1]
    gap = target - speed_now
    # Slowing down takes the braking limit; speeding up is taken as instant: the rollout
    # never travels less far than the vehicle might, whatever its acceleration.
    slowing = np.abs(target) < abs(speed_now)
    ramp = np.sign(gap) * np.minimum(np.abs(gap), limits.decel * k * dt)
    speeds = np.where(slowing, speed_now + ramp, np.broadcast_to(target, ramp.shape))
    previous = np.hstack([np.full((len(controls), 1), speed_now), speeds[:, :-1]])
    omega = controls[:, 1:2]
    headings = state[2] + omega * k * dt
    mid = headings - 0.5 * omega * dt
    travel = 0.5 * (previous + speeds) * dt
    steps_xy = np.stack([travel * np.cos(mid), travel * np.sin(mid)], axis=-1)
    positions = state[None, None, 0:2] + np.cumsum(steps_xy, axis=1)
    return positions, speeds, headings


def _holonomic_candidates(desired: FloatArray, limits: PlannerLimits) -> FloatArray:
    """(C, 2) held velocities: the controller's own, a fan of directions and speeds, zero."""
    angles = 2.0 * math.pi * np.arange(_DIRECTIONS) / _DIRECTIONS
    rows = [tuple(desired[:2])]
    for fraction in _SPEED_FRACTIONS[:-1]:
        s = fraction * limits.speed
        rows += [(s * math.cos(a), s * math.sin(a)) for a in angles]
    rows.append((0.0, 0.0))
    controls = np.array(rows, dtype=np.float64)
    norms = np.linalg.norm(controls, axis=1, keepdims=True)
    return np.asarray(controls * np.minimum(1.0, limits.speed / np.maximum(norms, 1e-300)))


def _holonomic_rollouts(
    state: FloatArray, velocity_now: FloatArray, controls: FloatArray, limits: PlannerLimits
) -> tuple[FloatArray, FloatArray, FloatArray]:
    steps, dt = limits.steps, limits.dt
    k = np.arange(1, steps + 1, dtype=np.float64)[None, :, None]
    # The velocity changes at once (a holonomic robot steers by its velocity; the braking
    # limit enters at the rollout's end, in the point where it would come to rest).
    velocities = np.broadcast_to(controls[:, None, :], (len(controls), steps, 2))
    del k
    previous = np.concatenate(
        [np.broadcast_to(velocity_now, (len(controls), 1, 2)), velocities[:, :-1]], axis=1
    )
    positions = state[None, None, 0:2] + np.cumsum(0.5 * (previous + velocities) * dt, axis=1)
    speeds = np.linalg.norm(velocities, axis=-1)
    headings = np.arctan2(velocities[..., 1], velocities[..., 0])
    return positions, speeds, headings


def reference_plan_motion(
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
        controls = _unicycle_candidates(u, limits, min_speed)
        forward = float(v_now @ np.array([math.cos(s[2]), math.sin(s[2])]))
        positions, speeds, headings = unicycle_rollouts(s, forward, controls, limits)
    else:
        controls = _holonomic_candidates(u, limits)
        positions, speeds, headings = _holonomic_rollouts(s, v_now, controls, limits)
    count, steps = speeds.shape
    # Where each rollout would come to rest if it braked at its end.
    brake = speeds[:, -1] ** 2 / (2.0 * limits.decel)
    rest = positions[:, -1] + brake[:, None] * np.stack(
        [np.cos(headings[:, -1]), np.sin(headings[:, -1])], axis=-1
    ) * np.sign(speeds[:, -1:])
    checked = np.concatenate([positions, rest[:, None, :]], axis=1)  # (C, S + 1, 2)
    here = s[None, 0:2]

    body = limits.radius + limits.margin
    soft_room = CLEAR_BUFFER * max(body, 1e-9)
    # Each hazard: clearances (C, Q, S'), its clearance now (Q,), the clearance it needs (Q,).
    hazards: list[tuple[FloatArray, FloatArray, FloatArray]] = [
        (
            wall_clearance(checked, world.lengths)[:, None, :],
            wall_clearance(here, world.lengths),
            np.array([body]),
        )
    ]
    reach = limits.speed * limits.horizon + float(np.max(brake, initial=0.0))
    near = [zone for zone in world.zones if box_gap(s[0:2], zone) <= reach + body + soft_room]
    zone_escapes: list[tuple[float, FloatArray]] = []
    if near:
        # One call per zone: the rollouts' points, then here and the gradient's probes.
        flat = np.vstack([checked.reshape(-1, 2), zone_probes(s[0:2], world.lengths)])
        signed = np.stack([clearance_to(flat, z, body + soft_room) for z in near], axis=1)
        probes = signed[-5:]  # (5, Z)
        for index in range(len(near)):
            gradient = np.array(
                [probes[1, index] - probes[2, index], probes[3, index] - probes[4, index]]
            )
            zone_escapes.append((float(probes[0, index]), gradient))
        hazards.append(
            (
                signed[:-5].reshape(count, steps + 1, len(near)).transpose(0, 2, 1),
                probes[0].copy(),
                np.full(len(near), body),
            )
        )

    times = limits.dt * np.arange(1, steps + 1, dtype=np.float64)
    # How far from here any checked point lies: bounds which peers' guesses can matter.
    from_here = checked - here[None, :, :]
    spread = float(np.sqrt(np.max(np.einsum("csj,csj->cs", from_here, from_here))))
    yielded: list[str] = []
    pushers: list[tuple[FloatArray, float]] = []
    futures: list[FloatArray] = []
    gaps: list[float] = []
    needs: list[float] = []
    firm: list[bool] = []  # the guess is where the peer would stop (not where it says it goes)
    approach = 0.0
    escape_reach = _ESCAPE_RANGE * max(limits.separation, body, 1e-9)
    approach_range = _APPROACH_RANGE * max(limits.separation, 1e-9)
    x0, y0 = float(s[0]), float(s[1])
    # First the cheap filters (plain floats), then every guess of the peers that pass, at once.
    close: list[tuple[PeerMotion, float, float, bool]] = []  # peer, gap now, need, yields
    for peer in world.peers:
        # Where the peer is now: its last state moved on by its velocity for the state's age.
        px = peer.position[0] + peer.age * peer.velocity[0]
        py = peer.position[1] + peer.age * peer.velocity[1]
        gap_now = math.hypot(px - x0, py - y0)
        peer_speed = math.hypot(*peer.velocity)
        if gap_now > 2.0 * reach + peer_speed * (limits.horizon + peer.age) + limits.separation:
            continue
        give_way = yields_to(agent, peer.agent)
        required = limits.separation + limits.margin
        if give_way:
            required += limits.yield_margin * (1.0 - urgency)
            yielded.append(peer.agent)
        if gap_now - required >= escape_reach and gap_now >= approach_range:
            # How far any guess of this peer can be from where it is now: its velocity
            # held, or any point of its path (the farthest vertex bounds every point).
            peer_reach = peer_speed * (limits.horizon + peer.age)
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
        where = np.array([px, py])
        # Round 6 (H-stand): the way out keeps clear of where the peer will be a horizon on.
        pushers.append((where + limits.horizon * np.asarray(peer.velocity), required))
        if gap_now < approach_range:
            # Coming at us, within range: prefer turning right (negative omega).
            closing = float((where - s[0:2]) @ (np.asarray(peer.velocity) - v_now))
            if closing < 0.0:
                approach = 1.0
    if close:
        # The yielder keeps clear of where the peer says it goes, where its velocity takes it
        # (a path can be half a second old) and where it is. The one with the right of way
        # keeps clear of where the peer is and, until it has stood for `STALL_GRACE_S`,
        # of where the peer says it goes: the yielder makes the room (its extra margin), and
        # a robot with the right of way held up by a yielder's plan never waits on it.
        braking = braking_all([c[0] for c in close], times, limits.decel)
        held = held_all([c[0] for c in close], times)
        wanted = [
            i for i, c in enumerate(close) if c[3] or stalled < STALL_GRACE_S
        ]  # whose intended path counts
        along_path = along_paths([close[i][0] for i in wanted], times, held[wanted])
        planned_by = dict(zip(wanted, along_path, strict=True))
        guesses: list[tuple[FloatArray, float, float, bool]] = []  # guess, gap, need, firm
        for index, (_, gap_now, required, give_way) in enumerate(close):
            guesses.append((braking[index], gap_now, required, True))
            if give_way:
                guesses.append((planned_by[index], gap_now, required, False))
                guesses.append((held[index], gap_now, required, False))
            elif stalled < STALL_GRACE_S:
                guesses.append((planned_by[index], gap_now, required, False))
        # A guess that stays farther than every checked point can reach plus its hard and
        # soft clearance adds nothing to any rollout's penetration or closeness.
        offsets = np.stack([g[0] for g in guesses]) - s[None, None, 0:2]
        nearest = np.einsum("gij,gij->gi", offsets, offsets).min(axis=1)
        for index, (guess, gap_now, required, is_firm) in enumerate(guesses):
            bound = spread + required + soft_room
            if gap_now >= bound and float(nearest[index]) >= bound**2:
                continue
            futures.append(guess)
            gaps.append(gap_now)
            needs.append(required)
            firm.append(is_firm)
    statics = len(hazards)  # edges and zones first; the peers' hazard (if any) after them
    if futures:
        # Every rollout point against the peer then, and where the rollout would come to rest
        # against where the peer is at the horizon: a robot that cannot stop short of a peer
        # by the next tick has no lawful move left then.
        # Where the peers would stop first, where they say they go after: when nothing is
        # lawful, a robot breaks a peer's plan before it breaks the room to stop.
        for tier in (True, False):
            chosen = [i for i, f in enumerate(firm) if f is tier]
            if not chosen:
                continue
            tier_futures = np.stack([futures[i] for i in chosen])  # (P, S, 2)
            ahead_of = np.concatenate([tier_futures, tier_futures[:, -1:]], axis=1)
            delta = checked[:, None, :, :] - ahead_of[None, :, :, :]  # (C, P, S + 1, 2)
            apart = np.sqrt(np.einsum("cpsj,cpsj->cps", delta, delta))
            hazards.append(
                (apart, np.array([gaps[i] for i in chosen]), np.array([needs[i] for i in chosen]))
            )
    promised = statics + (1 if any(firm) else 0)  # index of the plans' hazard, if any

    # Fast path: the controller's own control clear of every hazard with room to spare (no
    # soft term, so no hard one either) is driven as is; the other candidates' sums would
    # not change that (the choice below), so they are not made.
    current = 0.0
    clear = True
    for clearance, clearance_now, needed in hazards:
        current = max(current, float(np.maximum(0.0, needed - clearance_now).max()))
        clear = clear and bool(np.all(1.0 - (clearance[0] - needed[:, None]) / soft_room <= 0.0))
    if clear:
        chosen = controls[0].copy()
        return LocalPlan(
            control=chosen,
            path=positions[0].copy(),
            intervened=not np.allclose(chosen, u),
            penetration=current,
            yielded=tuple(sorted(yielded)),
        )

    penetration = np.zeros(count)
    fixed = np.zeros(count)  # penetration of the static hazards alone
    current = 0.0
    closeness = np.zeros(count)
    firm_pen = np.zeros(count)  # ... and of those with where the peers would stop
    for index, (clearance, clearance_now, needed) in enumerate(hazards):
        if index == statics:
            fixed = penetration.copy()
        if index == promised:
            firm_pen = penetration.copy()
        now_pen = np.maximum(0.0, needed - clearance_now)  # (Q,)
        worst = np.max(np.maximum(0.0, needed[None, :, None] - clearance), axis=2)  # (C, Q)
        current = max(current, float(np.max(now_pen)))
        # Not worse than now: only what exceeds the current penetration counts.
        excess = np.maximum(0.0, worst - now_pen[None, :] - 1e-12)
        penetration = np.maximum(penetration, np.max(excess, axis=1))
        soft = np.clip(1.0 - (clearance - needed[None, :, None]) / soft_room, 0.0, 1.0)
        closeness += np.sum(np.max(soft, axis=2) ** 2, axis=1)
    if statics == len(hazards):
        fixed = penetration.copy()
    if promised >= len(hazards):
        firm_pen = penetration.copy()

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
        error = positions[:, :n] - planned[None, :n]
        track = np.mean(np.sum(error * error, axis=-1), axis=1) / scale**2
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
        crawl = _SPEED_FRACTIONS[-2] * limits.speed
        if unicycle:
            faster = np.abs(controls[:, 0]) > crawl + 1e-9
        else:
            faster = np.linalg.norm(controls, axis=1) > crawl + 1e-9
        best = int(np.lexsort((cost, penetration, firm_pen, faster, fixed))[0])
    chosen = controls[best].copy()
    return LocalPlan(
        control=chosen,
        path=positions[best].copy(),
        intervened=best != 0 or not np.allclose(chosen, u),
        penetration=float(current + penetration[best]),
        yielded=tuple(sorted(yielded)),
    )


def held_all(peers: list[PeerMotion], t: FloatArray) -> FloatArray:
    """`held` of every peer: (P, S, 2)."""
    here = np.array([p.position for p in peers], dtype=np.float64)
    velocity = np.array([p.velocity for p in peers], dtype=np.float64)
    ages = np.array([p.age for p in peers], dtype=np.float64)
    return np.asarray(
        here[:, None, :] + (t[None, :, None] + ages[:, None, None]) * velocity[:, None, :]
    )


def along_paths(peers: list[PeerMotion], t: FloatArray, held: FloatArray) -> list[FloatArray]:
    """`predict_peer` (along the path) of every peer, `held` (P, S, 2) their velocities held:
    one (S, 2) each, the same numbers element by element; the paths of one length and step
    at once."""
    out: list[FloatArray] = list(held)
    groups: dict[tuple[int, float], list[int]] = {}
    for index, peer in enumerate(peers):
        if peer.path is not None and len(peer.path) >= 2:
            groups.setdefault((len(peer.path), peer.path_dt), []).append(index)
    for (points, path_dt), members in groups.items():
        paths = np.stack([np.asarray(peers[i].path, dtype=np.float64) for i in members])
        ages = np.array([peers[i].path_age for i in members], dtype=np.float64)
        along = (t[None, :] + ages[:, None]) / path_dt
        span = points - 1
        # Past its end the path goes on as its last step did (#16: a guess held at the end
        # of a 1.1 s path let two rovers meet; the live planner changed, so this did too).
        clipped = np.maximum(along, 0.0)
        low = np.minimum(np.floor(clipped).astype(np.int64), span - 1)
        frac = (clipped - low)[:, :, None]
        rows = np.arange(len(members))[:, None]
        between = paths[rows, low] * (1.0 - frac) + paths[rows, low + 1] * frac
        for row, member in enumerate(members):
            if along[row, 0] <= span:
                out[member] = between[row]
    return out


def braking_all(peers: list[PeerMotion], t: FloatArray, decel: float) -> FloatArray:
    """`braking` of every peer: (P, S, 2), the same numbers element by element."""
    here = np.array([p.position for p in peers], dtype=np.float64)
    velocity = np.array([p.velocity for p in peers], dtype=np.float64)
    ages = np.array([p.age for p in peers], dtype=np.float64)
    now = here + ages[:, None] * velocity
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    moving = speed > 0.0
    safe = np.where(moving, speed, 1.0)
    stop = speed / decel
    ts = np.minimum(t[None, :], stop[:, None])
    travelled = speed[:, None] * ts - 0.5 * decel * ts * ts
    ahead = now[:, None, :] + travelled[:, :, None] * (velocity / safe[:, None])[:, None, :]
    return np.asarray(np.where(moving[:, None, None], ahead, now[:, None, :]))


def polygon_signed_distance(points: FloatArray, polygon: FloatArray) -> FloatArray:
    """Signed distance (N,) from points (N, 2) to a simple polygon (M, 2): < 0 inside.

    Raises ValueError for a polygon of fewer than 3 vertices or arrays of the wrong shape.
    """
    p = np.asarray(points, dtype=np.float64)
    v = np.asarray(polygon, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {p.shape}")
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"polygon must have shape (M >= 3, 2), got {v.shape}")
    a = v
    b = np.roll(v, -1, axis=0)
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / length2, 0.0, 1.0)
    gap = ap - t[..., None] * ab[None, :, :]
    distance = np.sqrt(np.min(np.einsum("nmj,nmj->nm", gap, gap), axis=1))
    py = p[:, 1:2]
    straddles = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    dy = np.where(ab[:, 1] == 0.0, 1.0, ab[:, 1])
    crossing_x = a[None, :, 0] + (py - a[None, :, 1]) * ab[None, :, 0] / dy[None, :]
    inside = np.count_nonzero(straddles & (p[:, 0:1] < crossing_x), axis=1) % 2 == 1
    return np.asarray(np.where(inside, -distance, distance))


def box_gap(point: FloatArray, polygon: FloatArray) -> float:
    """Distance from a point (2,) to a polygon's bounding box (0 inside it)."""
    low = np.min(polygon, axis=0)
    high = np.max(polygon, axis=0)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(low - point, point - high))))


def clearance_to(points: FloatArray, polygon: FloatArray, beyond: float) -> FloatArray:
    """Signed distance (N,) from points (N, 2) to the polygon, exact for the points within
    `beyond` of its bounding box and for the last five (`zone_probes`); for the others,
    their distance to the box, which is no more than their true distance and at least
    `beyond`: a clearance that far out weighs nothing in the planner's sums, so the choice
    is the same as with every distance exact, for a fraction of the cost."""
    low = np.min(polygon, axis=0)
    high = np.max(polygon, axis=0)
    outside = np.maximum(0.0, np.maximum(low[None, :] - points, points - high[None, :]))
    gap = np.sqrt(np.einsum("ij,ij->i", outside, outside))
    exact = gap < beyond
    exact[-5:] = True
    out = gap.copy()
    out[exact] = polygon_signed_distance(points[exact], polygon)
    return out


def wall_clearance(points: FloatArray, lengths: tuple[float, float]) -> FloatArray:
    x, y = points[..., 0], points[..., 1]
    return np.asarray(np.minimum(np.minimum(x, lengths[0] - x), np.minimum(y, lengths[1] - y)))


def zone_probes(here: FloatArray, lengths: tuple[float, float]) -> FloatArray:
    """`here` (2,) and four points a step (1e-4 of the field) east, west, north and south
    of it: (5, 2), where a zone's signed distance and its gradient are taken."""
    step = 1e-4 * max(lengths)
    offsets = np.array([[0.0, 0.0], [step, 0.0], [-step, 0.0], [0.0, step], [0.0, -step]])
    return np.asarray(here[None, :] + offsets)
