"""The local planner's geometry: signed distances to polygons, edges and boxes.

Pure numpy; lengths in any one unit. `polygon_signed_distance` is the exact one; the
others bound it cheaply (see each).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "box_gap",
    "disc_clearances",
    "disc_gaps",
    "least_clearances",
    "polygon_signed_distance",
    "wall_clearance",
    "wall_clearance_at",
    "wall_clearance_xy",
    "zone_probes",
]


_EDGES: dict[bytes, tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = {}
_EDGES_KEPT = 256
"""Polygons whose edges are remembered: the planner asks of the same few zones every tick
(each asks about 20 numpy calls of a few dozen points; a fifth of them are the edges')."""


def _edges(
    polygon: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A polygon's (M, 2) next vertices, edge vectors, squared lengths (at least 1e-300)
    and edge rises (1 where flat), remembered by the polygon's bytes."""
    key = polygon.tobytes()
    known = _EDGES.get(key)
    if known is None:
        following = np.roll(polygon, -1, axis=0)
        edges = following - polygon
        length2 = np.maximum(np.einsum("ij,ij->i", edges, edges), 1e-300)
        rise = np.where(edges[:, 1] == 0.0, 1.0, edges[:, 1])
        if len(_EDGES) >= _EDGES_KEPT:
            _EDGES.clear()
        known = _EDGES[key] = (following, edges, length2, rise)
    return known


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
    b, ab, length2, dy = _edges(v)
    ap = p[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nmj,mj->nm", ap, ab) / length2, 0.0, 1.0)
    gap = ap - t[..., None] * ab[None, :, :]
    distance = np.sqrt(np.min(np.einsum("nmj,nmj->nm", gap, gap), axis=1))
    py = p[:, 1:2]
    straddles = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    crossing_x = a[None, :, 0] + (py - a[None, :, 1]) * ab[None, :, 0] / dy[None, :]
    inside = np.count_nonzero(straddles & (p[:, 0:1] < crossing_x), axis=1) % 2 == 1
    return np.asarray(np.where(inside, -distance, distance))


def box_gap(point: FloatArray, polygon: FloatArray) -> float:
    """Distance from a point (2,) to a polygon's bounding box (0 inside it)."""
    low = np.min(polygon, axis=0)
    high = np.max(polygon, axis=0)
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(low - point, point - high))))


def least_clearances(
    xs: FloatArray, ys: FloatArray, polygon: FloatArray, beyond: float, also: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Each row's least signed distance (C,) from the points xs, ys (C, P) to the polygon
    (M, 2): exact (the bits of `polygon_signed_distance`) wherever it is below `beyond`; a
    row whose points all lie `beyond` or more away gets +inf, which weighs as nothing in
    the planner's terms, as any clearance at least `beyond` does (its soft and hard terms
    are zero there). Also the exact distances (K,) of the points `also` (K, 2) (here and
    the gradient's probes), in the same call.

    Why: the planner needs only each rollout's least clearance to a zone, and the exact
    distance costs an (M,) pass per point. Two cheap lower bounds of it, the distance to
    the polygon's bounding box (for a point off the box) and to the disc round its
    vertices' mean that holds every vertex, leave the exact distance to a few points a
    row: the point with the least bound gives an upper bound of the row's least, and only
    points whose bound is below it can be lower. A regular polygon leaves about one
    point a row.

    Raises ValueError for shapes that differ or a polygon of fewer than 3 vertices.
    """
    if xs.shape != ys.shape or xs.ndim != 2:
        raise ValueError(f"xs and ys must have one shape (C, P), got {xs.shape} and {ys.shape}")
    if polygon.ndim != 2 or polygon.shape[1] != 2 or polygon.shape[0] < 3:
        raise ValueError(f"polygon must have shape (M >= 3, 2), got {polygon.shape}")
    low = np.min(polygon, axis=0)
    high = np.max(polygon, axis=0)
    centre = np.mean(polygon, axis=0)
    radius = math.sqrt(float(np.max(np.sum((polygon - centre) ** 2, axis=1))))
    gap_x = np.maximum(0.0, np.maximum(low[0] - xs, xs - high[0]))
    gap_y = np.maximum(0.0, np.maximum(low[1] - ys, ys - high[1]))
    box = np.hypot(gap_x, gap_y)
    radial = np.hypot(xs - centre[0], ys - centre[1]) - radius
    # A point off the box is off the polygon, so the box's gap bounds its distance; on the
    # box it may be inside (a negative distance), where only the disc's bound holds.
    bound = np.where(box > 0.0, np.maximum(box, radial), radial)
    # The bounds are exact in real numbers; a rounding allowance keeps them bounds in floats.
    bound -= 1e-9 * max(1.0, radius, float(np.max(np.abs(centre))))
    bound[bound >= beyond] = np.inf
    rows = np.arange(len(xs))
    first = np.argmin(bound, axis=1)
    result = np.full(len(xs), np.inf)
    live = np.isfinite(bound[rows, first])
    live_rows, live_first = rows[live], first[live]
    asked = np.concatenate(
        [also, np.stack([xs[live_rows, live_first], ys[live_rows, live_first]], axis=1)]
    )
    answers = polygon_signed_distance(asked, polygon)
    if not live.any():
        return result, answers[: len(also)]
    result[live_rows] = answers[len(also) :]
    below = bound < result[:, None]
    below[live_rows, live_first] = False
    if below.any():
        which_row, which_point = np.nonzero(below)
        exact = polygon_signed_distance(
            np.stack([xs[which_row, which_point], ys[which_row, which_point]], axis=1), polygon
        )
        np.minimum.at(result, which_row, exact)
    return result, answers[: len(also)]


def disc_gaps(point: FloatArray, discs: FloatArray) -> FloatArray:
    """Signed distance (D,) from a point (2,) to each disc of `discs` (D, 3): rows of
    (centre x, centre y, radius); < 0 inside."""
    return np.asarray(
        np.hypot(discs[:, 0] - point[0], discs[:, 1] - point[1]) - discs[:, 2], dtype=np.float64
    )


def disc_clearances(
    xs: FloatArray, ys: FloatArray, discs: FloatArray, beyond: float, also: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Each row's least signed distance (C, D) from the points xs, ys (C, P) to each disc
    of `discs` (D, 3): rows of (centre x, centre y, radius), < 0 inside; +inf where it is
    `beyond` or more (as `least_clearances`: such a clearance weighs as nothing). Also the
    exact distances (K, D) of the points `also` (K, 2).

    Why discs: a DD's keep-out is a circle. As a 16-sided polygon each one cost the
    planner a dozen numpy calls a tick (`least_clearances`): with 50 DDs active a core's
    tick took 11.6-14.9 ms (p50, in process), as discs 1.5 ms (notes/h-disc-round8.md).
    All of them are one (D, C, P) pass, and the distance is the circle's own.

    Raises ValueError for shapes that differ or discs that are not (D, 3).
    """
    if xs.shape != ys.shape or xs.ndim != 2:
        raise ValueError(f"xs and ys must have one shape (C, P), got {xs.shape} and {ys.shape}")
    if discs.ndim != 2 or discs.shape[1] != 3:
        raise ValueError(f"discs must have shape (D, 3), got {discs.shape}")
    centre_x = discs[:, 0, None, None]
    centre_y = discs[:, 1, None, None]
    gap = np.hypot(xs[None, :, :] - centre_x, ys[None, :, :] - centre_y)  # (D, C, P)
    least = np.min(gap, axis=2).T - discs[None, :, 2]  # (C, D)
    least[least >= beyond] = np.inf
    at_also = np.hypot(also[:, 0, None] - discs[None, :, 0], also[:, 1, None] - discs[None, :, 1])
    return least, at_also - discs[None, :, 2]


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
