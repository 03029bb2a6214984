"""The way out of a jam: which way a robot standing by edges, zones and peers should go.

The local planner (`agents.local_planner`) turns a stalled robot to face this direction and
rewards progress along it. Pure functions, the planner's units (any one length unit).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["escape_direction", "push"]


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
    the open."""
    x, y = float(here[0]), float(here[1])
    west, east = push(x - body, reach), push(lengths[0] - x - body, reach)
    south, north = push(y - body, reach), push(lengths[1] - y - body, reach)
    out = np.array([west - east, south - north])
    normals: list[FloatArray] = []  # out of the zones within reach
    for centre, gradient in zones:
        norm = math.sqrt(float(gradient.dot(gradient)))
        if norm > 0.0:
            out += push(centre - body, reach) * gradient / norm
            normals += [gradient / norm] if centre - body < reach else []
    for position, needed in peers:
        away = here - position
        gap = math.sqrt(float(away.dot(away)))
        if gap > 1e-12:
            out += push(gap - needed, reach) * away / gap
    # Never into an edge or zone within reach (peers on the open side outweighed the edge:
    # seed 0's r07 faced the south edge and stood); what is left runs along them.
    if (west > 0.0 and out[0] < 0.0) or (east > 0.0 and out[0] > 0.0):
        out[0] = 0.0
    if (south > 0.0 and out[1] < 0.0) or (north > 0.0 and out[1] > 0.0):
        out[1] = 0.0
    for normal in normals:
        out -= min(float(out @ normal), 0.0) * normal
    return out
