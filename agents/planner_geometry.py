"""The local planner's geometry: signed distances to polygons, edges and boxes.

Pure numpy; lengths in any one unit. `polygon_signed_distance` is the exact one; the
others bound it cheaply (see each).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "box_gap",
    "clearance_to",
    "polygon_signed_distance",
    "wall_clearance",
    "wall_clearance_at",
    "wall_clearance_xy",
    "zone_probes",
]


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


def wall_clearance_at(here: FloatArray, lengths: tuple[float, float]) -> FloatArray:
    """`wall_clearance` of one point (1,): in plain floats when no two distances tie and
    none is zero (then the least is the same bits), else numpy's."""
    x, y = float(here[0]), float(here[1])
    gaps = (x, lengths[0] - x, y, lengths[1] - y)
    if all(g > 0.0 for g in gaps) and len(set(gaps)) == 4:
        return np.array([min(gaps)])
    return wall_clearance(here[None, 0:2], lengths)


def wall_clearance_xy(x: FloatArray, y: FloatArray, lengths: tuple[float, float]) -> FloatArray:
    """`wall_clearance` of points given as x and y arrays of one shape: that shape."""
    return np.asarray(np.minimum(np.minimum(x, lengths[0] - x), np.minimum(y, lengths[1] - y)))


def zone_probes(here: FloatArray, lengths: tuple[float, float]) -> FloatArray:
    """`here` (2,) and four points a step (1e-4 of the field) east, west, north and south
    of it: (5, 2), where a zone's signed distance and its gradient are taken."""
    step = 1e-4 * max(lengths)
    offsets = np.array([[0.0, 0.0], [step, 0.0], [-step, 0.0], [0.0, step], [0.0, -step]])
    return np.asarray(here[None, :] + offsets)
