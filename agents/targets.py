"""Target distributions phi on the workspace [0, L1] x [0, L2] and their coefficients phi_k.

A `Target` is a tuple of frozen terms (Prabhakar et al., "High-level Planning for Dynamic-Task
Adaptation"):

- `Attraction(center, sigma, weight)`: an easter egg (EE), G(x) = exp(-1/2 |x-c|^2_{Sigma^-1})
  with Sigma = diag(sigma); `sigma` holds variances (the paper's Sigma = diag(0.01, 0.01)).
- `Avoidance(center, sigma, weight)`: a disabling device (DD), 1 - G(x).
- `Region(points, polygons, seed, weight)`: an operator's command, priority 1 on the grid cells
  its points fall in and on the cells whose centres lie inside its polygons, seeded uniform
  noise in [0, 0.001) on every other cell.
- `Uniform(weight)`: plain coverage.

Composition. The terms form groups, each normalized to integrate to 1 over the workspace:

    phi = (W_a phi_a + W_b phi_b + sum_r W_r phi_r + sum_u W_u / A) / W,
    W = W_a + W_b + sum_r W_r + sum_u W_u

    phi_a = (1/eta_a) sum_i a_i G_i,          a_i = weight_i / sum(attraction weights)
    phi_b = (1/eta_b) sum_j b_j (1 - G_j),    b_j = weight_j / sum(avoidance weights)
    phi_r = raster_r / integral(raster_r)     (one group per Region)

which is the paper's equation with the region terms added. The group weights are: W_a = 1 for
the attraction group and W_b = 1 for the avoidance group (the terms' own weights only share
out the group, as the paper's a_i and b_j), W_r = the Region's `weight`, W_u = the Uniform's
`weight`. So the EE-DD target is the mean of the normalized EE and DD terms, and a Region of
weight 1 counts as much as all the EEs together. With no terms phi is uniform, 1/A.

Quadrature. The Gaussian groups' phi_k need no 2-D grid (`agents.gaussians`, with its
measured error); tests/agents/test_targets.py asserts < 1e-9 (the brief asked < 1e-6). Only
Region terms are rasterized: their phi_k is the midpoint projection (`CosineBasis.project`)
of the raster at `resolution` cells along the longer side. A region is defined *on* that
raster (a point marks one cell), so every agent must use the same `resolution`
(DEFAULT_RESOLUTION) and the same seed to compute bit-identical phi_k.

Speed (one core of a shared Xeon, median of 2000 runs, K = 10): ee-dd 0.15-0.2 ms; ee-dd plus
a Region (2 points, a triangle) at DEFAULT_RESOLUTION 0.5-0.8 ms; 3 EEs, 2 DDs, 2 Regions
0.8 ms. The budget is 5 ms; tests/agents/test_targets.py checks the median.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.basis import CosineBasis, FloatArray
from agents.gaussians import gaussian_coefficients, gaussian_grid

DEFAULT_RESOLUTION = 100
"""Cells along the workspace's longer side for Region rasters and `density` figures."""

NOISE_LEVEL = 1e-3
"""Region noise is uniform in [0, NOISE_LEVEL) off the commanded cells (the paper's value)."""

DEFAULT_SIGMA = (0.01, 0.01)
"""The paper's Sigma = diag(0.01, 0.01) (variances, workspace units squared)."""


# --------------------------------------------------------------------------- validation


def _finite_pair(name: str, value: object) -> tuple[float, float]:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two finite numbers, got {value!r}") from None
    if array.shape != (2,):
        raise ValueError(f"{name} must have shape (2,), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}")
    return (float(array[0]), float(array[1]))


def _positive_pair(name: str, value: object) -> tuple[float, float]:
    pair = _finite_pair(name, value)
    if not (pair[0] > 0 and pair[1] > 0):
        raise ValueError(f"{name} must be positive variances, got {list(pair)}")
    return pair


def _weight(value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"weight must be a positive finite number, got {value!r}")
    weight = float(value)
    if not (math.isfinite(weight) and weight > 0):
        raise ValueError(f"weight must be a positive finite number, got {value!r}")
    return weight


def _point_list(name: str, value: object) -> tuple[tuple[float, float], ...]:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of (x, y) pairs, got {value!r}") from None
    if array.size == 0:
        return ()
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must have shape (P, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    return tuple((float(x), float(y)) for x, y in array)


def _check_basis(basis: object) -> CosineBasis:
    if not isinstance(basis, CosineBasis):
        raise ValueError(f"basis must be a CosineBasis, got {type(basis).__name__}")
    return basis


def _check_resolution(resolution: object) -> int:
    if isinstance(resolution, bool) or not isinstance(resolution, int | np.integer):
        raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
    if resolution < 2:
        raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
    return int(resolution)


def seed_from_id(command_id: str) -> int:
    """A Region seed every agent derives alike from a command id (not Python's salted hash).

    The first 6 bytes of SHA-256 of the UTF-8 id as an unsigned little-endian integer, so
    below 2**48: it survives JSON peers that hold numbers as doubles.
    """
    if not isinstance(command_id, str) or not command_id:
        raise ValueError(f"command_id must be a non-empty string, got {command_id!r}")
    return int.from_bytes(hashlib.sha256(command_id.encode("utf-8")).digest()[:6], "little")


# --------------------------------------------------------------------------- terms


@dataclass(frozen=True)
class Uniform:
    """Plain coverage of the whole workspace, 1/A, counted with group weight `weight`."""

    weight: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "weight", _weight(self.weight))

    def describe(self) -> dict[str, Any]:
        return {"kind": "uniform", "weight": self.weight}


@dataclass(frozen=True)
class Attraction:
    """An EE term: exp(-1/2 |x - center|^2_{Sigma^-1}), Sigma = diag(sigma) (variances)."""

    center: tuple[float, float]
    sigma: tuple[float, float] = DEFAULT_SIGMA
    weight: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _finite_pair("center", self.center))
        object.__setattr__(self, "sigma", _positive_pair("sigma", self.sigma))
        object.__setattr__(self, "weight", _weight(self.weight))

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "attraction",
            "center": list(self.center),
            "sigma": list(self.sigma),
            "weight": self.weight,
        }


@dataclass(frozen=True)
class Avoidance:
    """A DD term: 1 - exp(-1/2 |x - center|^2_{Sigma^-1}), Sigma = diag(sigma) (variances)."""

    center: tuple[float, float]
    sigma: tuple[float, float] = DEFAULT_SIGMA
    weight: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _finite_pair("center", self.center))
        object.__setattr__(self, "sigma", _positive_pair("sigma", self.sigma))
        object.__setattr__(self, "weight", _weight(self.weight))

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "avoidance",
            "center": list(self.center),
            "sigma": list(self.sigma),
            "weight": self.weight,
        }


@dataclass(frozen=True)
class Region:
    """An operator's region: commanded points (P, 2) and polygons (each (V, 2), V >= 3).

    On the grid of `resolution` cells it is 1 on the cells the points fall in and on the cells
    whose centres lie inside a polygon (even-odd rule per polygon, union over polygons; a
    polygon too small to contain a cell centre marks the cells of its vertices instead), and
    numpy `default_rng(seed)` noise in [0, 0.001) elsewhere. Callers derive `seed` from the
    command id (`seed_from_id`) so every agent draws the same noise and the same phi_k.
    Points outside the workspace (by more than 1e-9 units) mark nothing, and a polygon is
    clipped to the workspace by the rasterization itself: the part of a region that lies in
    the workspace is what counts.
    """

    points: tuple[tuple[float, float], ...] = ()
    polygons: tuple[tuple[tuple[float, float], ...], ...] = ()
    seed: int = 0
    weight: float = 1.0

    def __post_init__(self) -> None:
        points = _point_list("Region points", self.points)
        if isinstance(self.polygons, str | bytes) or not isinstance(
            self.polygons, Sequence | np.ndarray
        ):
            raise ValueError(
                f"Region polygons must be a sequence of polygons, got {self.polygons!r}"
            )
        polygons = []
        for index, polygon in enumerate(self.polygons):
            vertices = _point_list(f"Region polygons[{index}]", polygon)
            if len(vertices) < 3:
                raise ValueError(
                    f"Region polygons[{index}] must have shape (V, 2) with V >= 3, "
                    f"got {len(vertices)} vertices"
                )
            polygons.append(vertices)
        if not points and not polygons:
            raise ValueError("Region must have at least one point or polygon, got an empty region")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"Region seed must be an integer >= 0, got {seed!r}")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "polygons", tuple(polygons))
        object.__setattr__(self, "seed", int(seed))
        object.__setattr__(self, "weight", _weight(self.weight))

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "region",
            "points": [list(p) for p in self.points],
            "polygons": [[list(v) for v in polygon] for polygon in self.polygons],
            "seed": self.seed,
            "weight": self.weight,
        }

    def raster(self, basis: CosineBasis, resolution: int = DEFAULT_RESOLUTION) -> FloatArray:
        """The unnormalized priority map on `basis.grid_axes(resolution)`: -> (G1, G2)."""
        basis = _check_basis(basis)
        gx, gy = basis.grid_axes(_check_resolution(resolution))
        noise = np.random.default_rng(self.seed).random((gx.size, gy.size)) * NOISE_LEVEL
        marked = np.zeros(noise.shape, dtype=bool)
        if self.points:
            _mark_cells(marked, _in_workspace(np.array(self.points), basis), basis)
        for polygon in self.polygons:
            vertices = np.array(polygon)
            inside = polygon_mask(vertices, gx, gy)
            if not inside.any():
                _mark_cells(inside, _in_workspace(vertices, basis), basis)
            marked |= inside
        return np.where(marked, 1.0, noise)


def _in_workspace(points: FloatArray, basis: CosineBasis) -> FloatArray:
    """The points (P, 2) that lie in the workspace to 1e-9 units, clipped onto it: -> (Q, 2)."""
    lengths = np.array(basis.lengths)
    tol = 1e-9 * max(basis.lengths)
    keep = np.all((points >= -tol) & (points <= lengths + tol), axis=1)
    return np.clip(points[keep], 0.0, lengths)


Term = Uniform | Attraction | Avoidance | Region

_KINDS: dict[str, type[Uniform] | type[Attraction] | type[Avoidance] | type[Region]] = {
    "uniform": Uniform,
    "attraction": Attraction,
    "avoidance": Avoidance,
    "region": Region,
}
_FIELDS = {
    "uniform": {"weight"},
    "attraction": {"center", "sigma", "weight"},
    "avoidance": {"center", "sigma", "weight"},
    "region": {"points", "polygons", "seed", "weight"},
}


def term_from_description(description: Mapping[str, Any]) -> Term:
    """The term that `describe()` produced; raises ValueError on a bad kind or field."""
    if not isinstance(description, Mapping):
        raise ValueError(f"term description must be a mapping, got {type(description).__name__}")
    kind = description.get("kind")
    if kind not in _KINDS:
        raise ValueError(f"term kind must be one of {sorted(_KINDS)}, got {kind!r}")
    fields = {k: v for k, v in description.items() if k != "kind"}
    unknown = set(fields) - _FIELDS[kind]
    if unknown:
        raise ValueError(f"{kind} term has unknown fields {sorted(unknown)}")
    try:
        return _KINDS[kind](**fields)
    except TypeError as err:
        raise ValueError(f"bad {kind} term: {err}") from None


# --------------------------------------------------------------------------- geometry


def polygon_mask(vertices: FloatArray, gx: FloatArray, gy: FloatArray) -> NDArray[np.bool_]:
    """Which grid points (gx[i], gy[j]) lie inside a polygon (V, 2), even-odd rule: -> (G1, G2).

    Casts a ray along +x from every grid point. For each (row y_j, edge) that straddles y_j the
    crossing's x fixes how many grid points of that row lie left of it (searchsorted); a
    histogram of those counts, summed from the right, gives each point's number of crossings.
    `gx` must be increasing. Cost O(V G2 + G1 G2), no loop over cells.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
        raise ValueError(f"vertices must have shape (V, 2) with V >= 3, got {v.shape}")
    x1, y1 = v[:, 0], v[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    y = gy[:, None]  # (G2, 1) against edges (V,)
    straddles = (y1 > y) != (y2 > y)
    dy = np.where(y2 != y1, y2 - y1, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):  # only off straddling edges
        x_cross = x1 + (y - y1) / dy * (x2 - x1)  # (G2, V); (y - y1) / dy in [0, 1] on them
    left_of = np.searchsorted(gx, x_cross, side="left")  # points with gx < x_cross
    rows = np.broadcast_to(np.arange(gy.size)[:, None], left_of.shape)
    n1 = gx.size + 1
    hist = np.bincount((rows * n1 + left_of)[straddles], minlength=gy.size * n1).reshape(
        gy.size, n1
    )
    crossings = np.cumsum(hist[:, ::-1], axis=1)[:, ::-1]  # crossings[j, m] = sum hist[j, m:]
    return (crossings[:, 1:] % 2 == 1).T


def _mark_cells(marked: NDArray[np.bool_], points: FloatArray, basis: CosineBasis) -> None:
    """Set the cells of `marked` (G1, G2) that points (P, 2) fall in; a point on a cell edge
    belongs to the cell above it, one on the far boundary to the last cell."""
    g1, g2 = marked.shape
    i = np.clip(np.floor(points[:, 0] * (g1 / basis.lengths[0])).astype(np.int64), 0, g1 - 1)
    j = np.clip(np.floor(points[:, 1] * (g2 / basis.lengths[1])).astype(np.int64), 0, g2 - 1)
    marked[i, j] = True


# --------------------------------------------------------------------------- the target


def _shares(weights: Sequence[float]) -> list[float]:
    """Positive finite weights as fractions summing to 1; scaled by the largest first, so
    no sum overflows whatever the weights."""
    top = max(weights)
    scaled = [w / top for w in weights]
    total = math.fsum(scaled)  # in [1, len(weights)]
    return [w / total for w in scaled]


@dataclass(frozen=True)
class Target:
    """phi as a tuple of terms; the composition rule is in the module docstring.

    The terms' order matters only to the last bit of floating point; `agents.roles` sorts
    events by id so that every agent builds the same tuple.
    """

    terms: tuple[Term, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.terms, str | bytes) or not isinstance(self.terms, Sequence):
            raise ValueError(f"terms must be a sequence of terms, got {self.terms!r}")
        for index, term in enumerate(self.terms):
            if not isinstance(term, Uniform | Attraction | Avoidance | Region):
                raise ValueError(f"terms[{index}] must be a target term, got {term!r}")
        object.__setattr__(self, "terms", tuple(self.terms))

    def describe(self) -> dict[str, Any]:
        return {"kind": "target", "terms": [t.describe() for t in self.terms]}

    def _groups(
        self,
    ) -> tuple[list[Attraction], list[Avoidance], list[Region], list[Uniform]]:
        attract = [t for t in self.terms if isinstance(t, Attraction)]
        avoid = [t for t in self.terms if isinstance(t, Avoidance)]
        regions = [t for t in self.terms if isinstance(t, Region)]
        uniforms = [t for t in self.terms if isinstance(t, Uniform)]
        return attract, avoid, regions, uniforms

    def coefficients(
        self, basis: CosineBasis, resolution: int = DEFAULT_RESOLUTION, refine: int = 1
    ) -> FloatArray:
        """phi_k of the normalized phi: -> (K, K).

        Gaussian and uniform groups are integrated per axis (no grid); Region groups are
        projected from their raster at `resolution`. `refine` subdivides the 1-D panels
        (for convergence checks only).
        """
        basis = _check_basis(basis)
        resolution = _check_resolution(resolution)
        area = basis.lengths[0] * basis.lengths[1]
        uniform_k = np.zeros(basis.shape)
        uniform_k[0, 0] = area / basis.norms[0, 0]  # int F_k over the workspace
        attract, avoid, regions, uniforms = self._groups()
        groups: list[tuple[float, FloatArray]] = []
        if attract:
            coef = np.zeros(basis.shape)
            mass = 0.0
            for share, term in zip(_shares([t.weight for t in attract]), attract, strict=True):
                g_k, g_mass = gaussian_coefficients(basis, term.center, term.sigma, refine)
                coef += share * g_k
                mass += share * g_mass
            add_group(groups, 1.0, coef, mass)
        if avoid:
            coef = np.zeros(basis.shape)
            mass = 0.0
            for share, dd in zip(_shares([t.weight for t in avoid]), avoid, strict=True):
                g_k, g_mass = gaussian_coefficients(basis, dd.center, dd.sigma, refine)
                coef += share * (uniform_k - g_k)
                mass += share * (area - g_mass)
            add_group(groups, 1.0, coef, mass, scale=area)
        for region in regions:
            raster = region.raster(basis, resolution)
            mass = float(raster.sum()) * area / raster.size
            add_group(groups, region.weight, basis.project(raster), mass)
        for uniform in uniforms:
            groups.append((uniform.weight, uniform_k / area))
        return combine_groups(groups, uniform_k / area)

    def density(self, basis: CosineBasis, resolution: int = DEFAULT_RESOLUTION) -> FloatArray:
        """The normalized phi at the cell centres of `basis.grid_axes(resolution)`: -> (G1, G2).

        Gaussian groups use the exact normalization of `coefficients`, so
        `basis.project(density)` converges to `coefficients` as the grid refines; Region
        groups are normalized on their raster, so for them the two agree at any resolution.
        """
        basis = _check_basis(basis)
        resolution = _check_resolution(resolution)
        gx, gy = basis.grid_axes(resolution)
        area = basis.lengths[0] * basis.lengths[1]
        attract, avoid, regions, uniforms = self._groups()
        shape = (gx.size, gy.size)
        groups: list[tuple[float, FloatArray]] = []
        if attract:
            values = np.zeros(shape)
            mass = 0.0
            for share, term in zip(_shares([t.weight for t in attract]), attract, strict=True):
                _, g_mass = gaussian_coefficients(basis, term.center, term.sigma)
                values += share * gaussian_grid(gx, gy, term.center, term.sigma)
                mass += share * g_mass
            add_group(groups, 1.0, values, mass)
        if avoid:
            values = np.zeros(shape)
            mass = 0.0
            for share, dd in zip(_shares([t.weight for t in avoid]), avoid, strict=True):
                _, g_mass = gaussian_coefficients(basis, dd.center, dd.sigma)
                values += share * (1.0 - gaussian_grid(gx, gy, dd.center, dd.sigma))
                mass += share * (area - g_mass)
            add_group(groups, 1.0, values, mass, scale=area)
        for region in regions:
            raster = region.raster(basis, resolution)
            add_group(groups, region.weight, raster, float(raster.sum()) * area / raster.size)
        for uniform in uniforms:
            groups.append((uniform.weight, np.full(shape, 1.0 / area)))
        return combine_groups(groups, np.full(shape, 1.0 / area))


def add_group(
    groups: list[tuple[float, FloatArray]],
    weight: float,
    values: FloatArray,
    mass: float,
    scale: float = 0.0,
) -> None:
    """Append a group normalized by its `mass`, or nothing if it has no mass to normalize.

    An attraction group wholly outside the workspace, an avoidance so wide that 1 - G
    vanishes everywhere (its mass lost to cancellation against the area `scale`), or a
    region with no cell in the workspace would otherwise divide by zero: such a group
    asks nothing of the workspace, so it is left out, and the others share phi.
    """
    if math.isfinite(mass) and mass > 0 and mass > 1e-12 * scale:
        normalized = values / mass
        if np.all(np.isfinite(normalized)):
            groups.append((weight, normalized))


def combine_groups(groups: Sequence[tuple[float, FloatArray]], uniform: FloatArray) -> FloatArray:
    """The weighted mean of normalized groups (weight, values); `uniform` if there are none.

    Shares come from `_shares`, so no weights, however large, overflow their sum.
    """
    if not groups:
        return uniform
    shares = _shares([weight for weight, _ in groups])
    total = np.zeros(uniform.shape)
    for share, (_, values) in zip(shares, groups, strict=True):
        total += share * values
    return total


def target_from_description(description: Mapping[str, Any]) -> Target:
    """The Target that `Target.describe()` produced; raises ValueError on bad input."""
    if not isinstance(description, Mapping) or description.get("kind") != "target":
        raise ValueError(
            f"target description must be a mapping with kind 'target', got {description!r}"
        )
    terms = description.get("terms")
    if isinstance(terms, str | bytes) or not isinstance(terms, Sequence):
        raise ValueError(f"target terms must be a list of term descriptions, got {terms!r}")
    extra = set(description) - {"kind", "terms"}
    if extra:
        raise ValueError(f"target description has unknown fields {sorted(extra)}")
    return Target(tuple(term_from_description(t) for t in terms))


def reconstruct(
    basis: CosineBasis, coefficients: FloatArray, resolution: int = DEFAULT_RESOLUTION
) -> FloatArray:
    """sum_k phi_k F_k on the cell centres of `basis.grid_axes(resolution)`: (K, K) -> (G1, G2)."""
    return _check_basis(basis).reconstruct(coefficients, _check_resolution(resolution))


# --------------------------------------------------------------------------- paper targets


def uniform_target() -> Target:
    """Uniform coverage (no terms)."""
    return Target(())


def bimodal_target() -> Target:
    """Two equal EEs at (0.3, 0.3) and (0.7, 0.7), sd 0.1 (variance 0.01) on each axis."""
    return Target((Attraction((0.3, 0.3), (0.01, 0.01)), Attraction((0.7, 0.7), (0.01, 0.01))))


def ee_dd_target() -> Target:
    """An EE at (0.7, 0.3) and a DD at (0.3, 0.7), Sigma = diag(0.01, 0.01): the mean of the
    normalized attraction and the normalized avoidance."""
    return Target((Attraction((0.7, 0.3), (0.01, 0.01)), Avoidance((0.3, 0.7), (0.01, 0.01))))
