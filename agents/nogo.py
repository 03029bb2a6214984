"""No-go zones in the target: phi with zero mass inside polygons, renormalized.

A robot must never be sent into a no-go zone, so the target density there is zero: the
ergodic controller then has no reason to go in, and the local planner (another module) only
has to keep plans out of it, not fight the target. The composition is:

1. phi on the cell-centred grid of `CosineBasis.grid_axes(resolution)` (a raster from
   `Target.density`, or the reconstruction of given coefficients, clipped at zero: a
   truncated cosine series rings below zero near sharp features);
2. every cell whose centre lies inside a zone (even-odd rule, `agents.targets.polygon_mask`)
   set to zero;
3. divided by its integral (midpoint rule), so the mass over the workspace is 1 again;
4. projected onto the basis (`CosineBasis.project`).

The coefficients are then what the basis can say about that density: with K coefficients per
axis, a zone narrower than about one wavelength ``2 L / K`` keeps some mass in the
reconstruction (Gibbs ringing); the grid density itself is exactly zero there.

Pure numpy, deterministic: every replica composing the same inputs gets the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agents.basis import CosineBasis, FloatArray
from agents.targets import DEFAULT_RESOLUTION, polygon_mask

__all__ = [
    "check_polygons",
    "free_density",
    "free_phik",
    "zone_mass",
    "zones_mask",
]


def check_polygons(polygons: Sequence[object]) -> tuple[FloatArray, ...]:
    """Each polygon as a finite float (V, 2) array with V >= 3, in workspace units.

    Raises:
        ValueError: naming the polygon that is not a finite (V, 2) array with V >= 3.
    """
    out = []
    for index, polygon in enumerate(polygons):
        v = np.asarray(polygon, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ValueError(
                f"zone {index}: vertices must have shape (V, 2) with V >= 3, got {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"zone {index}: vertices must be finite")
        out.append(v)
    return tuple(out)


def zones_mask(
    basis: CosineBasis, polygons: Sequence[object], resolution: int = DEFAULT_RESOLUTION
) -> NDArray[np.bool_]:
    """Which cells of the `basis.grid_axes(resolution)` grid have their centre inside any
    zone: polygons, each (V, 2) in workspace units -> (G1, G2) bool.

    Raises:
        ValueError: if a polygon is malformed (`check_polygons`) or `resolution` < 2.
    """
    gx, gy = basis.grid_axes(resolution)
    inside = np.zeros((gx.size, gy.size), dtype=bool)
    for v in check_polygons(polygons):
        inside |= polygon_mask(v, gx, gy)
    return inside


def free_density(density: FloatArray, basis: CosineBasis, polygons: Sequence[object]) -> FloatArray:
    """A density on the cell-centred grid (G1, G2) with zero inside the zones, clipped at
    zero and renormalized so that its midpoint integral over the workspace is 1.

    The grid's resolution is its longer side's cell count. -> (G1, G2), units^-2.

    Raises:
        ValueError: if `density` is not a finite 2-D array, a polygon is malformed, or no
            mass is left outside the zones (they cover the field, or phi lives only there).
    """
    values = np.asarray(density, dtype=np.float64)
    if values.ndim != 2 or min(values.shape) < 2:
        raise ValueError(f"density must have shape (G1, G2) with G >= 2, got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("density must be finite")
    resolution = max(values.shape)
    mask = zones_mask(basis, polygons, resolution)
    if mask.shape != values.shape:
        raise ValueError(f"density of shape {values.shape} is not on the basis's grid {mask.shape}")
    free = np.where(mask, 0.0, np.clip(values, 0.0, None))
    cell = (basis.lengths[0] / values.shape[0]) * (basis.lengths[1] / values.shape[1])
    mass = float(free.sum()) * cell
    if not mass > 0:
        raise ValueError("no target mass left outside the no-go zones")
    return free / mass


def free_phik(
    phi: FloatArray,
    basis: CosineBasis,
    polygons: Sequence[object],
    resolution: int = DEFAULT_RESOLUTION,
) -> tuple[FloatArray, FloatArray]:
    """phi without the zones: (its density on the grid (G1, G2), its coefficients (K, K)).

    `phi` is either coefficients of shape `basis.shape` (reconstructed on the grid of
    `resolution` cells along the longer side) or a density on a cell-centred grid (its own
    shape sets the resolution). Without zones the coefficients are returned as given (a
    raster is projected), so an agent without zones flies exactly the analytic target.

    Raises:
        ValueError: as `free_density`.
    """
    values = np.asarray(phi, dtype=np.float64)
    is_coefficients = values.shape == basis.shape
    density = basis.reconstruct(values, resolution) if is_coefficients else values
    if not polygons:
        coefficients = values if is_coefficients else basis.project(values)
        return density, np.array(coefficients, dtype=np.float64)
    free = free_density(density, basis, polygons)
    return free, basis.project(free)


def zone_mass(density: FloatArray, basis: CosineBasis, polygons: Sequence[object]) -> float:
    """The midpoint integral of a grid density (G1, G2) over the cells inside the zones."""
    values = np.asarray(density, dtype=np.float64)
    mask = zones_mask(basis, polygons, max(values.shape))
    cell = (basis.lengths[0] / values.shape[0]) * (basis.lengths[1] / values.shape[1])
    return float(values[mask].sum()) * cell
