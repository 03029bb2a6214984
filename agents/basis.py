"""Cosine basis on a rectangle, evaluated in separable form.

F_k(x) = (1/h_k) prod_i cos(k_i pi x_i / L_i) on [0, L1] x [0, L2], with h_k the true norm so
that ||F_k||_2 = 1 (Mathew & Mezic 2011). Every evaluation works on a batch of points at once:
per-axis cosines of shape (P, K) and then an outer product, never a Python loop over k.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# ndarray.all without its Python wrapper (the same ufunc reduce): points are checked per c_k.
_all = np.logical_and.reduce


def check_points(points: object, lengths: tuple[float, float] | None = None) -> FloatArray:
    """Return `points` as a float array of shape (P, 2), or raise ValueError naming the shape."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim == 1 and array.shape == (2,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"points must have shape (P, 2), got {array.shape}")
    if not _all(np.isfinite(array), None):
        raise ValueError("points must be finite, got NaN or inf")
    return array


@dataclass(frozen=True)
class CosineBasis:
    """The first `k` cosine modes per axis on [0, L1] x [0, L2].

    Attributes computed once: `indices` (K, K, 2) integer wave numbers, `norms` h_k (K, K),
    `weights` Lambda_k = (1 + |k|^2)^(-(v+1)/2) with v = 2, shape (K, K).
    """

    k: int = 10
    lengths: tuple[float, float] = (1.0, 1.0)
    indices: NDArray[np.int64] = field(init=False, repr=False, compare=False)
    norms: FloatArray = field(init=False, repr=False, compare=False)
    weights: FloatArray = field(init=False, repr=False, compare=False)
    wave: tuple[FloatArray, FloatArray] = field(init=False, repr=False, compare=False)
    wave_rows: FloatArray = field(init=False, repr=False, compare=False)
    """`wave` as one (2, K) array."""

    def __post_init__(self) -> None:
        if not isinstance(self.k, int) or isinstance(self.k, bool) or self.k < 1:
            raise ValueError(f"k must be an integer >= 1, got {self.k!r}")
        lengths = tuple(float(v) for v in self.lengths)
        if len(lengths) != 2 or not all(math.isfinite(v) and v > 0 for v in lengths):
            raise ValueError(f"lengths must be two positive finite numbers, got {self.lengths!r}")
        object.__setattr__(self, "lengths", lengths)
        ks = np.arange(self.k)
        k1, k2 = np.meshgrid(ks, ks, indexing="ij")
        indices = np.stack([k1, k2], axis=-1)
        axis_norm_sq = [np.where(ks == 0, length, length / 2.0) for length in lengths]
        norms = np.sqrt(np.outer(axis_norm_sq[0], axis_norm_sq[1]))
        weights = (1.0 + k1**2 + k2**2) ** (-1.5)
        wave = (ks * np.pi / lengths[0], ks * np.pi / lengths[1])
        object.__setattr__(self, "indices", indices)
        object.__setattr__(self, "norms", norms)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "wave", wave)
        object.__setattr__(self, "wave_rows", np.stack(wave))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.k, self.k)

    def axis_terms(
        self, points: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Per-axis cosines and their derivatives for points (P, 2): four arrays of shape (P, K).

        Returns (cos_x, cos_y, dcos_x, dcos_y) where cos_x[p, i] = cos(i pi x_p / L1) and
        dcos_x is its derivative with respect to x.
        """
        wx, wy = self.wave
        ax = points[:, 0:1] * wx
        ay = points[:, 1:2] * wy
        return np.cos(ax), np.cos(ay), -wx * np.sin(ax), -wy * np.sin(ay)

    def values(self, points: object) -> FloatArray:
        """F_k at each point: (P, 2) -> (P, K, K)."""
        pts = check_points(points)
        # The cosines of `axis_terms` only, the same operations (so the same bits), without
        # the derivatives: a peer's c_k message evaluates its plan here (`SwarmSum`).
        # Both axes in one multiply and one cosine, (P, 2, K): the products of `axis_terms`,
        # and np.cos works element by element, so the same bits in fewer numpy calls (a
        # numpy call costs more than its work on these small arrays).
        cosines = np.cos(pts[:, :, None] * self.wave_rows)
        return (cosines[:, 0, :, None] * cosines[:, 1, None, :]) / self.norms

    def gradients(self, points: object) -> FloatArray:
        """grad F_k at each point: (P, 2) -> (P, K, K, 2)."""
        pts = check_points(points)
        cx, cy, dx, dy = self.axis_terms(pts)
        gx = (dx[:, :, None] * cy[:, None, :]) / self.norms
        gy = (cx[:, :, None] * dy[:, None, :]) / self.norms
        return np.stack([gx, gy], axis=-1)

    def weighted_sum(self, coefficients: FloatArray, points: object) -> FloatArray:
        """sum_k a_k F_k(x) for each point: a (K, K), points (P, 2) -> (P,).

        Computed as cos_x @ (a / h) @ cos_y^T row by row, O(P K^2).
        """
        pts = check_points(points)
        a = self._check_coefficients(coefficients) / self.norms
        cx, cy, _, _ = self.axis_terms(pts)
        return np.einsum("pi,ij,pj->p", cx, a, cy, optimize=True)

    def weighted_gradient(self, coefficients: FloatArray, points: object) -> FloatArray:
        """sum_k a_k grad F_k(x) for each point: a (K, K), points (P, 2) -> (P, 2)."""
        pts = check_points(points)
        a = self._check_coefficients(coefficients) / self.norms
        cx, cy, dx, dy = self.axis_terms(pts)
        ay = cy @ a.T
        return np.stack([np.sum(dx * ay, axis=1), np.sum(cx * (dy @ a.T), axis=1)], axis=1)

    def reconstruct(self, coefficients: FloatArray, resolution: int = 100) -> FloatArray:
        """sum_k a_k F_k on a cell-centred grid: (K, K) -> (resolution_x, resolution_y).

        The grid keeps the aspect ratio: the longer side gets `resolution` cells.
        """
        a = self._check_coefficients(coefficients) / self.norms
        gx, gy = self.grid_axes(resolution)
        cx = np.cos(np.outer(gx, self.wave[0]))
        cy = np.cos(np.outer(gy, self.wave[1]))
        return cx @ a @ cy.T

    def grid_axes(self, resolution: int) -> tuple[FloatArray, FloatArray]:
        """Cell centres along each axis for a grid whose longer side has `resolution` cells."""
        if resolution < 2:
            raise ValueError(f"resolution must be >= 2, got {resolution}")
        n1 = max(2, round(resolution * self.lengths[0] / max(self.lengths)))
        n2 = max(2, round(resolution * self.lengths[1] / max(self.lengths)))
        gx = (np.arange(n1, dtype=np.float64) + 0.5) * (self.lengths[0] / n1)
        gy = (np.arange(n2, dtype=np.float64) + 0.5) * (self.lengths[1] / n2)
        return gx, gy

    def project(self, density: FloatArray) -> FloatArray:
        """Coefficients of a density sampled at the cell centres of `grid_axes`: (G1, G2) -> (K, K).

        Midpoint quadrature as two matrix products, cos_x^T D cos_y * cell area / h_k. For a
        smooth density the error falls as the grid's cell size squared.
        """
        density = np.asarray(density, dtype=np.float64)
        if density.ndim != 2:
            raise ValueError(f"density must have shape (G1, G2), got {density.shape}")
        g1, g2 = density.shape
        gx = (np.arange(g1) + 0.5) * (self.lengths[0] / g1)
        gy = (np.arange(g2) + 0.5) * (self.lengths[1] / g2)
        cx = np.cos(np.outer(gx, self.wave[0]))
        cy = np.cos(np.outer(gy, self.wave[1]))
        cell = (self.lengths[0] / g1) * (self.lengths[1] / g2)
        return (cx.T @ density @ cy) * cell / self.norms

    def _check_coefficients(self, coefficients: FloatArray) -> FloatArray:
        a = np.asarray(coefficients, dtype=np.float64)
        if a.shape != self.shape:
            raise ValueError(f"coefficients must have shape {self.shape}, got {a.shape}")
        return a


def ergodic_metric(basis: CosineBasis, ck: FloatArray, phik: FloatArray) -> float:
    """sum_k Lambda_k (c_k - phi_k)^2 for coefficient arrays of shape (K, K)."""
    ck = basis._check_coefficients(ck)
    phik = basis._check_coefficients(phik)
    return float(np.sum(basis.weights * (ck - phik) ** 2))
