"""phi_k kept up to date one event at a time: composing costs O(K^2), not O(events).

`compose_target(role, events, regions).coefficients(basis)` integrates every active event
again, about 50-100 us each, so with thousands of active events (a flood of valid DDs) one
recompose would cost seconds. `TargetComposer` computes the same phi_k (the rule in
`agents.targets`) from group sums it updates when one event or one owner's regions change:

    attraction group:  A_k = sum_i w_i g_ik,   M = sum_i w_i m_i,          phi_a,k = A_k / M
    avoidance group:   B_k = W U_k - sum_j w_j g_jk,  N = W area - sum_j w_j m_j,  ... B_k / N

with g_ik = int G_i F_k and m_i = int G_i (`agents.targets.gaussian_coefficients`), U_k =
int F_k and W = sum_j w_j. The group sums are exact: every weight and every g_ik, m_i is
written as an integer multiple of 2**-`SCALE_BITS` (Python integers, no overflow for any
finite weight) and the sums are integer sums, so adding and removing an event is exact, no
rounding drifts however many events come and go, and the result does not depend on the
order the events arrived in: every agent with the same active events computes bit-identical
phi_k. Against `Target.coefficients`, which sums shares in floating point, the difference is
rounding (tests/agents/test_composition.py checks 1e-12 relative).

Region groups (one per region of an operator's command, a handful) are rasterized once
when their command arrives and kept; composing sorts them as `compose_target` does.

Cost (measured by tests/agents/test_composition.py's timing print, K = 10): `set_event`
one `gaussian_coefficients` plus K^2 integer products; `coefficients` K^2 integer divisions
plus the regions' sum, independent of the number of events.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.roles import EventSpec, RegionSpec, Role
from agents.targets import (
    DEFAULT_RESOLUTION,
    add_group,
    combine_groups,
    gaussian_coefficients,
)

SCALE_BITS = 128
"""Fixed-point resolution of the group sums: values are integer multiples of 2**-128
(3e-39; the smallest term an admitted event contributes, a weight of 1e-3 times the mass
of a Gaussian of variance 1e-6, is 6e-9)."""

_GROUPS = ("attract", "avoid")


def _fixed(value: float) -> int:
    """`value` (finite) as the nearest-below integer multiple of 2**-SCALE_BITS, times
    2**SCALE_BITS: exact arithmetic on Python integers, so no finite value overflows."""
    numerator, denominator = float(value).as_integer_ratio()
    return (numerator << SCALE_BITS) // denominator


def _fixed_array(values: FloatArray) -> list[int]:
    """`_fixed` of every value (the same integers, faster: scaling by a power of two is
    exact, and so is `int` of a float, which truncates as floor does for the magnitudes
    that are whole after scaling)."""
    scaled = np.ldexp(values.ravel(), SCALE_BITS)
    if not np.all(np.isfinite(scaled)):
        return [_fixed(v) for v in values.ravel().tolist()]
    return [math.floor(v) for v in scaled.tolist()]


class _GroupSum:
    """sum_i q(w_i) q(g_ik), sum_i q(w_i) q(m_i) and sum_i q(w_i), exactly."""

    __slots__ = ("coef", "count", "mass", "weight")

    def __init__(self, size: int) -> None:
        self.coef = [0] * size
        self.mass = 0
        self.weight = 0
        self.count = 0

    def add(self, sign: int, weight: int, coef: list[int], mass: int) -> None:
        self.coef = [a + sign * weight * g for a, g in zip(self.coef, coef, strict=True)]
        self.mass += sign * weight * mass
        self.weight += sign * weight
        self.count += sign


class TargetComposer:
    """The coefficients of `compose_target(role, events, regions)` on `basis`, kept up to
    date by `set_event` and `set_regions`; `coefficients` is O(K^2 + regions)."""

    def __init__(
        self, basis: CosineBasis, role: Role, resolution: int = DEFAULT_RESOLUTION
    ) -> None:
        if not isinstance(basis, CosineBasis):
            raise ValueError(f"basis must be a CosineBasis, got {type(basis).__name__}")
        if not isinstance(role, Role):
            raise ValueError(f"role must be a Role, got {role!r}")
        self.basis = basis
        self.role = role
        self.resolution = resolution
        self._area = basis.lengths[0] * basis.lengths[1]
        self._uniform_k = np.zeros(basis.shape)
        self._uniform_k[0, 0] = self._area / basis.norms[0, 0]
        size = self._uniform_k.size
        self._sums = {group: _GroupSum(size) for group in _GROUPS}
        self._terms: dict[str, tuple[str, float, tuple[float, float], tuple[float, float]]] = {}
        """What each event id contributes now: (group, weight, center, sigma)."""
        self._regions: dict[str, list[tuple[tuple[object, ...], float, FloatArray, float]]] = {}
        """Each owner's regions: (sort key, weight, projected raster, mass)."""

    def __len__(self) -> int:
        """How many events contribute a term."""
        return len(self._terms)

    def set_event(self, event_id: str, spec: EventSpec | None) -> None:
        """`event_id` now contributes `spec` (None, or an event its role ignores: nothing).

        Raises ValueError only if `spec` is not an EventSpec or names another id.
        """
        if spec is not None and not isinstance(spec, EventSpec):
            raise ValueError(f"spec must be an EventSpec or None, got {spec!r}")
        if spec is not None and spec.id != event_id:
            raise ValueError(f"spec is for event {spec.id!r}, not {event_id!r}")
        new = None
        if spec is not None:
            action = self.role.action(spec.kind)
            if action in _GROUPS:
                new = (action, spec.weight, spec.position, spec.sigma)
        old = self._terms.get(event_id)
        if old == new:
            return
        if old is not None:
            self._apply(-1, *old)
            del self._terms[event_id]
        if new is not None and self._apply(1, *new):
            self._terms[event_id] = new

    def _apply(
        self,
        sign: int,
        group: str,
        weight: float,
        center: tuple[float, float],
        sigma: tuple[float, float],
    ) -> bool:
        """Add (sign 1) or remove (-1) one term; False if it cannot count (not finite)."""
        g_k, g_mass = gaussian_coefficients(self.basis, center, sigma)
        if not (np.all(np.isfinite(g_k)) and math.isfinite(g_mass)):
            return False
        self._sums[group].add(sign, _fixed(weight), _fixed_array(g_k), _fixed(g_mass))
        return True

    def set_regions(self, owner: str, regions: Sequence[RegionSpec]) -> None:
        """`owner`'s regions (an operator's active command; () once it is cleared)."""
        if not self.role.follow_regions or not regions:
            self._regions.pop(owner, None)
            return
        cached = []
        for spec in regions:
            if not isinstance(spec, RegionSpec):
                raise ValueError(f"regions must be RegionSpec, got {spec!r}")
            raster = spec.to_region().raster(self.basis, self.resolution)
            mass = float(raster.sum()) * self._area / raster.size
            cached.append((spec.sort_key(), spec.weight, self.basis.project(raster), mass))
        self._regions[owner] = cached

    def coefficients(self) -> FloatArray:
        """phi_k: -> (K, K), finite, equal to `compose_target(...).coefficients` up to
        rounding. Never raises."""
        shape = self.basis.shape
        groups: list[tuple[float, FloatArray]] = []
        attract = self._sums["attract"]
        if attract.count > 0 and attract.mass > 0 and attract.weight > 0:
            normalized = np.array([a / attract.mass for a in attract.coef]).reshape(shape)
            mass = attract.mass / (attract.weight << SCALE_BITS)
            add_group(groups, 1.0, normalized * mass, mass)
        avoid = self._sums["avoid"]
        if avoid.count > 0 and avoid.weight > 0:
            total = avoid.weight
            uniform = _fixed_array(self._uniform_k)
            numerator = [total * u - b for u, b in zip(uniform, avoid.coef, strict=True)]
            mass_fixed = total * _fixed(self._area) - avoid.mass
            if mass_fixed > 0:
                normalized = np.array([n / mass_fixed for n in numerator]).reshape(shape)
                mass = mass_fixed / (total << SCALE_BITS)
                add_group(groups, 1.0, normalized * mass, mass, scale=self._area)
        regions = sorted(
            (region for cached in self._regions.values() for region in cached),
            key=lambda region: region[0],  # only the keys: equal keys keep their order
        )
        for _, weight, projection, mass in regions:
            add_group(groups, weight, projection, mass)
        return combine_groups(groups, self._uniform_k / self._area)
