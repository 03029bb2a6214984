"""agents.nogo: phi with zero mass inside no-go zones, renormalized."""

from __future__ import annotations

import numpy as np
import pytest

from agents.basis import CosineBasis
from agents.nogo import free_density, free_phik, zone_mass, zones_mask
from agents.targets import Attraction, Target, uniform_target

ZONE = ((0.3, 0.3), (0.6, 0.3), (0.6, 0.6), (0.3, 0.6))
TRIANGLE = ((0.7, 0.1), (0.95, 0.1), (0.8, 0.3))


def cell_area(basis: CosineBasis, density: np.ndarray) -> float:
    return basis.lengths[0] / density.shape[0] * basis.lengths[1] / density.shape[1]


@pytest.mark.parametrize("lengths", [(1.0, 1.0), (1.0, 0.6)])
def test_the_grid_density_is_zero_inside_and_sums_to_one(lengths: tuple[float, float]) -> None:
    basis = CosineBasis(10, lengths)
    phi = Target((Attraction((0.45, 0.45), (0.02, 0.02)),)).density(basis)
    free = free_density(phi, basis, [ZONE, TRIANGLE])
    assert zone_mass(free, basis, [ZONE, TRIANGLE]) == 0.0
    assert free.sum() * cell_area(basis, free) == pytest.approx(1.0, abs=1e-12)
    assert np.all(free >= 0)
    # Outside the zones phi keeps its shape: only the scale changed.
    outside = ~zones_mask(basis, [ZONE, TRIANGLE], max(free.shape))
    ratio = free[outside] / np.where(phi[outside] > 0, phi[outside], 1.0)
    assert np.ptp(ratio[phi[outside] > 1e-9]) < 1e-9


@pytest.mark.parametrize("k", [10, 20])
def test_the_coefficients_carry_almost_no_mass_into_the_zone(k: int) -> None:
    basis = CosineBasis(k, (1.0, 1.0))
    uniform = uniform_target().density(basis)
    _, phik = free_phik(uniform, basis, [ZONE])
    reconstructed = basis.reconstruct(phik, 100)
    # The zone holds 9 % of a uniform phi; what K coefficients leave there is Gibbs ringing,
    # falling with K (printed by this test: 0.013 at K=10, 0.006 at K=20).
    inside = zone_mass(reconstructed, basis, [ZONE])
    print(f"K={k}: mass inside the zone {inside:.4f} (uniform: 0.09)")
    assert inside < 0.2 * 0.09 * (10 / k)
    assert phik[0, 0] * basis.norms[0, 0] == pytest.approx(1.0, abs=1e-9)  # mass 1


def test_coefficients_in_give_the_same_as_the_raster_in_without_zones() -> None:
    basis = CosineBasis(8, (1.0, 1.0))
    phik = uniform_target().coefficients(basis)
    density, same = free_phik(phik, basis, [])
    assert np.array_equal(same, phik) and density.shape == (100, 100)
    _, free = free_phik(phik, basis, [ZONE])
    assert free[0, 0] * basis.norms[0, 0] == pytest.approx(1.0, abs=1e-9)
    assert not np.allclose(free, phik)


def test_zones_that_cover_everything_or_bad_polygons_raise() -> None:
    basis = CosineBasis(6, (1.0, 1.0))
    phi = uniform_target().density(basis)
    whole = ((-0.1, -0.1), (1.1, -0.1), (1.1, 1.1), (-0.1, 1.1))
    with pytest.raises(ValueError, match="no target mass"):
        free_density(phi, basis, [whole])
    with pytest.raises(ValueError, match=r"zone 0: vertices must have shape"):
        free_density(phi, basis, [((0.1, 0.1), (0.2, 0.2))])
    with pytest.raises(ValueError, match="finite"):
        free_density(phi, basis, [((0.1, 0.1), (0.2, np.nan), (0.3, 0.1))])
    with pytest.raises(ValueError, match="not on the basis's grid"):
        free_density(np.ones((100, 50)), basis, [ZONE])
