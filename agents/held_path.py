"""The path a vehicle drove through a stall of its controller, from the command it held.

A starved controller (its process got no CPU for seconds) sends no command, and a
single-integrator vehicle holds the last one, mirrored at the walls it meets
(`swarmd.vehicle.sim.SimVehicle`, and `agents.walls.bounce` at every tick). The next fix
shows where it ended. Where that fix lies on (or near) the held command's mirrored line,
that line is the path the vehicle drove, and its samples are the agent's statistics for
the stall: a stall credited as nothing left the agent's c_k (and every peer's view of it)
seconds short of where it really went, and the swarm never covered for what it did not
know had been covered. Where the fix lies off the line (the vehicle stopped, or was
driven), the path is unknown: None.
"""

from __future__ import annotations

import math

import numpy as np

from agents.basis import FloatArray
from agents.walls import fold

__all__ = ["held_path", "nearest_image"]


def nearest_image(point: FloatArray, near: FloatArray, lengths: FloatArray) -> FloatArray:
    """The mirror image of `point` (2,) nearest `near` (2,), unfolded coordinates.

    The images of x in [0, L] under reflection at the walls are +-x + 2 m L; per axis the
    nearer of the two families' closest members.
    """
    period = 2.0 * lengths
    direct = point + period * np.round((near - point) / period)
    mirrored = -point + period * np.round((near + point) / period)
    return np.where(np.abs(direct - near) <= np.abs(mirrored - near), direct, mirrored)


# Candidate moments (per stall) at which the new command may have reached the vehicle.
SWITCH_CANDIDATES = 64


def held_path(
    start: FloatArray,
    velocity: FloatArray,
    end: FloatArray,
    duration: float,
    dt: float,
    lengths: tuple[float, float],
    tolerance: float,
    before: FloatArray | None = None,
    switch_by: float = 0.0,
) -> FloatArray | None:
    """Points (S + 1, 2), S = ceil(duration / dt), at spacing duration / S, from `start` (2,)
    to `end` (2,): the line `velocity` (2,) units/s drives from `start`, mirrored into
    [0, L1] x [0, L2], its end bent straight onto `end` (the residual spread linearly along
    the line). None when `end` is further than `tolerance` (units) from where the held
    velocity leads.

    `before` (2,): the velocity the vehicle held until the new one reached it, at most
    `switch_by` seconds after the fix. A process starved in the middle of its tick sends
    its command late, so the vehicle drove the old one for a while first; the switch is
    put at the earliest moment that explains `end`. Bound it by what is known (the tick's
    own duration): over seconds, some switch moment explains any end (the mirror images of
    a point lie on a lattice of period 2 L).

    Raises ValueError for a non-positive duration or dt, or a negative tolerance.
    """
    if not (math.isfinite(duration) and duration > 0 and math.isfinite(dt) and dt > 0):
        raise ValueError(f"duration and dt must be positive, got {duration!r} and {dt!r}")
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0 units, got {tolerance!r}")
    size = np.asarray(lengths, dtype=np.float64)
    origin = np.asarray(start, dtype=np.float64).reshape(2)
    speed = np.asarray(velocity, dtype=np.float64).reshape(2)
    old = speed if before is None else np.asarray(before, dtype=np.float64).reshape(2)
    target = np.asarray(end, dtype=np.float64).reshape(2)
    # Unfolded end points for each switch moment w: start + w old + (duration - w) speed.
    latest = min(max(switch_by, 0.0), duration) if before is not None else 0.0
    switches = np.linspace(0.0, latest, SWITCH_CANDIDATES + 1)
    ends = origin + duration * speed + switches[:, None] * (old - speed)
    period = 2.0 * size
    direct = target + period * np.round((ends - target) / period)
    mirrored = -target + period * np.round((ends + target) / period)
    images = np.where(np.abs(direct - ends) <= np.abs(mirrored - ends), direct, mirrored)
    misses = np.hypot(*(images - ends).T)
    fits = np.flatnonzero(misses <= tolerance)
    if fits.size == 0:
        return None
    # The earliest switch that fits: a command is sent a few ms after its fix, and a late
    # one is the rarer case (a later candidate may fit by meeting another mirror image).
    best = int(fits[0])
    switch, residual = switches[best], images[best] - ends[best]
    steps = max(math.ceil(duration / dt - 1e-9), 1)
    times = np.linspace(0.0, duration, steps + 1)
    early = np.minimum(times, switch)[:, None]
    line = origin + early * old + (times[:, None] - early) * speed
    bent = line + (times / duration)[:, None] * residual
    folded, _ = fold(bent, size)
    return np.asarray(folded)
