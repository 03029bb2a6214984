"""The way out of a jam: which way a robot standing by edges, zones and peers should go.

The local planner (`agents.local_planner`) turns a stalled robot to face this direction and
rewards progress along it. Pure functions, the planner's units (any one length unit).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["BOXED_IN", "escape_direction", "push", "widest_opening"]


def push(extra: float, reach: float) -> float:
    """How hard a hazard `extra` beyond the clearance it needs pushes: 1 at the limit, 0 at
    `reach` beyond it, up to 2 when already broken."""
    return min(max(1.0 - extra / reach, 0.0), 2.0)


def escape_direction(
    here: FloatArray,
    lengths: tuple[float, float],
    body: float,
    zones: list[tuple[float, FloatArray]],
    peers: list[tuple[FloatArray, float]],
    reach: float,
) -> FloatArray:
    """The way out (2,), not normalised: the sum of unit pushes away from the edges, zones
    (each as its signed distance at `here` and that distance's gradient, `_ZONE_PROBES`)
    and peers (position, clearance needed) that are within `reach` of their limit; zero in
    the open. Never into an edge or zone within reach. Boxed in (the pushes cancel: the sum
    shorter than `BOXED_IN`), the middle of the widest opening between the hazards
    (`widest_opening`) makes up the rest, so the way out stays steady."""
    x, y = float(here[0]), float(here[1])
    west, east = push(x - body, reach), push(lengths[0] - x - body, reach)
    south, north = push(y - body, reach), push(lengths[1] - y - body, reach)
    out = np.array([west - east, south - north])
    edges = (west, east, south, north)
    # Where each hazard lies, seen from here (unit vectors): edges and zones within reach
    # close the half of the circle towards them, peers one bearing.
    sides = [
        np.array(d)
        for d, p in zip(((-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)), edges, strict=True)
        if p > 0.0
    ]
    points: list[FloatArray] = []
    normals: list[FloatArray] = []  # out of the zones within reach
    for centre, gradient in zones:
        norm = math.sqrt(float(gradient.dot(gradient)))
        if norm > 0.0:
            out += push(centre - body, reach) * gradient / norm
            if centre - body < reach:
                normals.append(gradient / norm)
                sides.append(-gradient / norm)
    for position, needed in peers:
        away = here - position
        gap = math.sqrt(float(away.dot(away)))
        if gap > 1e-12:
            strength = push(gap - needed, reach)
            out += strength * away / gap
            if strength > 0.0:
                points.append(-away / gap)
    out = _along_hazards(out, edges, normals)
    size = math.sqrt(float(out.dot(out)))
    if size < BOXED_IN and len(sides) + len(points) >= 2:
        # Boxed in: the pushes cancel and what is left points anywhere from tick to tick; a
        # robot turning to it, or to the controller's own turn, dithers on the spot (seed 1's
        # r06 in the south-west corner, seed 0's r10 by the north-east corner, a peer on each
        # open side: +-0.8 rad/s every other tick for seconds, notes/h-stand/README.md).
        out = out + (BOXED_IN - size) * widest_opening(sides, points)
    return out


BOXED_IN = 0.1
"""A way out shorter than this (a tenth of one hazard's push at its limit) is boxed in."""

_OPENINGS = 72  # directions tried for the widest opening (5 degrees apart)


def widest_opening(sides: list[FloatArray], points: list[FloatArray]) -> FloatArray:
    """The unit vector (2,) of the direction farthest in angle from every hazard: `sides`
    (unit vectors towards edges or zones, each closing the half circle towards it; a
    direction along it is open) and `points` (unit vectors towards peers); zero when the
    sides leave no direction open."""
    angles = 2.0 * math.pi * np.arange(_OPENINGS) / _OPENINGS
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (D, 2)
    room = np.full(_OPENINGS, math.pi)
    for side in sides:
        # Angle beyond the closed half circle (negative: into it).
        room = np.minimum(room, np.arccos(np.clip(directions @ side, -1.0, 1.0)) - 0.5 * math.pi)
    for point in points:
        room = np.minimum(room, np.arccos(np.clip(directions @ point, -1.0, 1.0)))
    best = int(np.argmax(room))
    return directions[best].copy() if room[best] > 1e-9 else np.zeros(2)


def _along_hazards(
    out: FloatArray, edges: tuple[float, float, float, float], normals: list[FloatArray]
) -> FloatArray:
    """`out` with no part into an edge (pushing: west, east, south, north) or a zone within
    reach (their outward normals): what is left runs along them."""
    west, east, south, north = edges
    out = out.copy()
    # Never into an edge or zone within reach (peers on the open side outweighed the edge:
    # seed 0's r07 faced the south edge and stood); what is left runs along them.
    if (west > 0.0 and out[0] < 0.0) or (east > 0.0 and out[0] > 0.0):
        out[0] = 0.0
    if (south > 0.0 and out[1] < 0.0) or (north > 0.0 and out[1] > 0.0):
        out[1] = 0.0
    for normal in normals:
        out -= min(float(out @ normal), 0.0) * normal
    return out
