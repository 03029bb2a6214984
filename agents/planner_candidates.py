"""The local planner's candidates: the vehicle's limits, the held controls it tries and
their rollouts (`agents.local_planner.plan_motion` scores them).

Unicycle: a grid of speeds and turn rates and the controller's own control, clipped to
the limits (the grid once per limits); holonomic: a fan of headings and speeds. Rollouts
hold each control over the horizon: a higher speed at once, a lower one at the braking
limit. Pure numpy; lengths in any one unit, seconds, radians.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "DIRECTIONS",
    "SPEED_FRACTIONS",
    "TURN_FRACTIONS",
    "PlannerLimits",
    "clip_controls",
    "holonomic_candidates",
    "holonomic_rollouts",
    "rollout_points",
    "step_times",
    "unicycle_candidates",
    "unicycle_rollouts",
]

# Candidate grid: speeds as fractions of the top speed, turn rates as fractions of the limit.
SPEED_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.0)
TURN_FRACTIONS = (-1.0, -0.6, -0.3, -0.1, 0.0, 0.1, 0.3, 0.6, 1.0)
DIRECTIONS = 16  # holonomic candidates: headings around the circle


@dataclass(frozen=True)
class PlannerLimits:
    """What the vehicle can do and how much room it needs (lengths in the planner's unit).

    speed: top speed (unit/s); turn_rate: rad/s (unicycle); decel: braking, unit/s^2 (the
    rollouts take speeding up as instant, the conservative side for any acceleration);
    radius: the robot's body; separation: least distance between two robots' centres;
    margin: slack added to every hard clearance; yield_margin: extra room a yielder keeps
    from a peer with the right of way; skid_steer: forward speed and turn share the motors
    (|v|/speed + |omega|/turn_rate <= 1, and the robot may turn in place); horizon: rollout
    length (s); dt: rollout step (s).

    Raises ValueError for a non-positive speed, turn rate, deceleration,
    horizon or step, or a negative radius, separation or margin.
    """

    speed: float
    turn_rate: float = 3.0
    decel: float = 1e9
    radius: float = 0.0
    separation: float = 0.0
    margin: float = 0.0
    yield_margin: float = 0.0
    skid_steer: bool = False
    horizon: float = 2.0
    dt: float = 0.1

    def __post_init__(self) -> None:
        for name in ("speed", "turn_rate", "decel", "horizon", "dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"planner {name} must be a positive finite number, got {value!r}")
        for name in ("radius", "separation", "margin", "yield_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"planner {name} must be a finite number >= 0, got {value!r}")

    @functools.cached_property
    def steps(self) -> int:
        """Rollout steps: the horizon in steps, at least one (computed once)."""
        return max(1, round(self.horizon / self.dt))


@functools.lru_cache(maxsize=16)
def _unicycle_grid(speed: float, turn_rate: float, min_speed: float) -> FloatArray:
    """(1 + G, 2): a free first row (the controller's own control), then the grid."""
    speeds = [f * speed for f in SPEED_FRACTIONS]
    if min_speed < 0.0:
        speeds.append(max(min_speed, -0.5 * speed))
    grid = [(v, f * turn_rate) for v in speeds for f in TURN_FRACTIONS]
    out = np.array([(0.0, 0.0), *grid], dtype=np.float64)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=16)
def step_times(steps: int, dt: float) -> FloatArray:
    """(S,) the rollout's times (s): `dt * k` for k = 1..S (read-only, shared)."""
    out = dt * np.arange(1, steps + 1, dtype=np.float64)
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


@functools.lru_cache(maxsize=16)
def _clipped_grid(limits: PlannerLimits, min_speed: float) -> FloatArray:
    """`_unicycle_grid` clipped to the limits (read-only; row 0 is the caller's)."""
    controls = _unicycle_grid(limits.speed, limits.turn_rate, min_speed).copy()
    clip_controls(controls, limits, min_speed)
    controls.flags.writeable = False
    return controls


def _clip(value: float, low: float, high: float) -> float:
    """`np.clip` of one float between finite bounds, the same bits (NaN stays NaN, a
    value equal to a bound is kept: -0.0 stays -0.0)."""
    if value != value:
        return value
    value = low if value < low else value
    return high if value > high else value


def unicycle_candidates(desired: FloatArray, limits: PlannerLimits, min_speed: float) -> FloatArray:
    """(C, 2) held controls (v, omega): a grid, the controller's own, and standing still."""
    controls = _clipped_grid(limits, min_speed).copy()
    if limits.skid_steer or not math.isfinite(min_speed):
        own = desired[None, :2].copy()
        clip_controls(own, limits, min_speed)
        controls[0] = own[0]
    else:
        v, omega = float(desired[0]), float(desired[1])
        controls[0] = (
            _clip(v, min_speed, limits.speed),
            _clip(omega, -limits.turn_rate, limits.turn_rate),
        )
    return controls


@functools.lru_cache(maxsize=16)
def _ramp_limit(steps: int, dt: float, decel: float) -> tuple[FloatArray, FloatArray]:
    """(S,) step counts k = 1..S and how much the speed may drop by each (read-only)."""
    k = np.arange(1, steps + 1, dtype=np.float64)
    drop = decel * k * dt
    k.flags.writeable = drop.flags.writeable = False
    return k, drop


def rollout_points(
    state: FloatArray, speed_now: float, controls: FloatArray, limits: PlannerLimits
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`unicycle_rollouts` with the positions as points (2, C, S + 1): x then y, the last
    step left for the caller (the rest point); the same numbers."""
    steps, dt = limits.steps, limits.dt
    k, drop = _ramp_limit(steps, dt, limits.decel)
    target = controls[:, 0:1]
    gap = target - speed_now
    # Slowing down takes the braking limit; speeding up is taken as instant: the rollout
    # never travels less far than the vehicle might, whatever its acceleration.
    slowing = np.abs(target) < abs(speed_now)
    ramp = np.sign(gap) * np.minimum(np.abs(gap), drop)
    speeds = np.where(slowing, speed_now + ramp, target)
    previous = np.empty_like(speeds)
    previous[:, 0] = speed_now
    previous[:, 1:] = speeds[:, :-1]
    omega = controls[:, 1:2]
    headings = state[2] + omega * k * dt
    mid = headings - 0.5 * omega * dt
    travel = 0.5 * (previous + speeds) * dt
    points = np.empty((2, len(controls), steps + 1))
    trig = np.empty((2, len(controls), steps))
    np.cos(mid, out=trig[0])
    np.sin(mid, out=trig[1])
    trig *= travel
    np.add(np.cumsum(trig, axis=2), state[0:2, None, None], out=points[:, :, :steps])
    return points, speeds, headings


def unicycle_rollouts(
    state: FloatArray, speed_now: float, controls: FloatArray, limits: PlannerLimits
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Positions (C, S, 2), speeds (C, S) and headings (C, S) of held (v, omega) controls:
    a higher speed at once, a lower one at the braking limit."""
    points, speeds, headings = rollout_points(state, speed_now, controls, limits)
    return np.stack([points[0, :, :-1], points[1, :, :-1]], axis=-1), speeds, headings


def holonomic_candidates(desired: FloatArray, limits: PlannerLimits) -> FloatArray:
    """(C, 2) held velocities: the controller's own, a fan of directions and speeds, zero."""
    angles = 2.0 * math.pi * np.arange(DIRECTIONS) / DIRECTIONS
    rows = [tuple(desired[:2])]
    for fraction in SPEED_FRACTIONS[:-1]:
        s = fraction * limits.speed
        rows += [(s * math.cos(a), s * math.sin(a)) for a in angles]
    rows.append((0.0, 0.0))
    controls = np.array(rows, dtype=np.float64)
    norms = np.linalg.norm(controls, axis=1, keepdims=True)
    return np.asarray(controls * np.minimum(1.0, limits.speed / np.maximum(norms, 1e-300)))


def holonomic_rollouts(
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
