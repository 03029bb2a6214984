"""agents.basis: orthonormality, norms, gradients, projection and validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.basis import CosineBasis, check_points, ergodic_metric

RECTANGLES = [(1.0, 1.0), (1.0, 0.6), (0.35, 1.0)]
finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


def midpoint_grid(basis: CosineBasis, n: int) -> tuple[np.ndarray, float]:
    """Cell centres (P, 2) of an n-per-longer-side grid and the cell area."""
    gx, gy = basis.grid_axes(n)
    x, y = np.meshgrid(gx, gy, indexing="ij")
    cell = basis.lengths[0] / gx.size * basis.lengths[1] / gy.size
    return np.stack([x.ravel(), y.ravel()], axis=1), cell


@pytest.mark.parametrize("lengths", RECTANGLES)
def test_orthonormal_on_a_rectangle(lengths: tuple[float, float]) -> None:
    basis = CosineBasis(6, lengths)
    points, cell = midpoint_grid(basis, 240)
    values = basis.values(points).reshape(points.shape[0], -1)
    gram = values.T @ values * cell
    np.testing.assert_allclose(gram, np.eye(36), atol=1e-10)


@pytest.mark.parametrize("lengths", RECTANGLES)
def test_norms_for_non_square_lengths(lengths: tuple[float, float]) -> None:
    basis = CosineBasis(5, lengths)
    l1, l2 = lengths
    for k1 in range(5):
        for k2 in range(5):
            expected = (l1 if k1 == 0 else l1 / 2) * (l2 if k2 == 0 else l2 / 2)
            assert basis.norms[k1, k2] ** 2 == pytest.approx(expected, rel=1e-14)
    # and numerically: int prod cos^2 = h_k^2
    points, cell = midpoint_grid(basis, 300)
    cx, cy, _, _ = basis.axis_terms(points)
    squares = np.einsum("pi,pj->ij", cx**2, cy**2) * cell
    np.testing.assert_allclose(squares, basis.norms**2, rtol=1e-10)


def test_indices_and_weights() -> None:
    basis = CosineBasis(4, (1.0, 0.5))
    assert basis.indices.shape == (4, 4, 2)
    assert basis.indices[2, 3].tolist() == [2, 3]
    assert basis.weights[2, 3] == pytest.approx((1 + 4 + 9) ** -1.5)
    np.testing.assert_allclose(basis.wave[1], np.arange(4) * np.pi / 0.5)


@settings(max_examples=30, deadline=None)
@given(
    coefficients=arrays(np.float64, (5, 5), elements=finite),
    point=st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 0.6)),
)
def test_weighted_gradient_equals_finite_differences(
    coefficients: np.ndarray, point: tuple[float, float]
) -> None:
    basis = CosineBasis(5, (1.0, 0.6))
    x = np.array(point)
    eps = 1e-6
    numeric = np.empty(2)
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = eps
        up = basis.weighted_sum(coefficients, x + step)[0]
        down = basis.weighted_sum(coefficients, x - step)[0]
        numeric[axis] = (up - down) / (2 * eps)
    analytic = basis.weighted_gradient(coefficients, x)[0]
    np.testing.assert_allclose(analytic, numeric, atol=1e-6 * (1 + np.abs(coefficients).sum()))


@settings(max_examples=30, deadline=None)
@given(
    coefficients=arrays(np.float64, (4, 4), elements=finite),
    points=arrays(np.float64, (7, 2), elements=st.floats(0.0, 1.0)),
)
def test_batched_forms_agree_with_values_and_gradients(
    coefficients: np.ndarray, points: np.ndarray
) -> None:
    basis = CosineBasis(4, (1.0, 0.8))
    values = basis.values(points)
    gradients = basis.gradients(points)
    np.testing.assert_allclose(
        basis.weighted_sum(coefficients, points),
        np.einsum("pij,ij->p", values, coefficients),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        basis.weighted_gradient(coefficients, points),
        np.einsum("pijd,ij->pd", gradients, coefficients),
        atol=1e-12,
    )


@pytest.mark.parametrize("lengths", RECTANGLES)
def test_project_recovers_a_band_limited_density(lengths: tuple[float, float]) -> None:
    basis = CosineBasis(6, lengths)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    grid = basis.reconstruct(a, 120)
    # the cell-centred midpoint rule is exactly orthogonal for cosines (DCT-II)
    np.testing.assert_allclose(basis.project(grid), a, atol=1e-11)


def test_grid_axes_keep_the_aspect_ratio() -> None:
    basis = CosineBasis(3, (1.0, 0.6))
    gx, gy = basis.grid_axes(100)
    assert (gx.size, gy.size) == (100, 60)
    assert gx[0] == pytest.approx(0.005) and gy[-1] == pytest.approx(0.6 - 0.005)


def test_ergodic_metric_is_a_weighted_square_distance() -> None:
    basis = CosineBasis(3)
    a = np.arange(9.0).reshape(3, 3)
    assert ergodic_metric(basis, a, a) == 0.0
    b = a.copy()
    b[1, 2] += 2.0
    assert ergodic_metric(basis, a, b) == pytest.approx(4.0 * (1 + 1 + 4) ** -1.5)


@pytest.mark.parametrize("k", [0, -1, 2.5, True])
def test_bad_k_raises(k: object) -> None:
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        CosineBasis(k)  # type: ignore[arg-type]


@pytest.mark.parametrize("lengths", [(1.0, 0.0), (1.0, -1.0), (float("nan"), 1.0), (1.0, 1.0, 1.0)])
def test_bad_lengths_raise(lengths: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="lengths must be two positive finite numbers"):
        CosineBasis(3, lengths)  # type: ignore[arg-type]


@pytest.mark.parametrize("points", [np.zeros((3, 3)), np.zeros(3), np.zeros((2, 2, 2))])
def test_points_of_the_wrong_shape_raise(points: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"points must have shape \(P, 2\)"):
        check_points(points)


def test_nan_points_raise() -> None:
    with pytest.raises(ValueError, match="points must be finite"):
        CosineBasis(3).values([[0.5, float("nan")]])


def test_bad_coefficients_and_grids_raise() -> None:
    basis = CosineBasis(3)
    with pytest.raises(ValueError, match=r"coefficients must have shape \(3, 3\), got \(4, 4\)"):
        basis.weighted_sum(np.zeros((4, 4)), [[0.5, 0.5]])
    with pytest.raises(ValueError, match=r"coefficients must have shape \(3, 3\)"):
        ergodic_metric(basis, np.zeros((3, 3)), np.zeros(9))
    with pytest.raises(ValueError, match="resolution must be >= 2"):
        basis.grid_axes(1)
    with pytest.raises(ValueError, match=r"density must have shape \(G1, G2\)"):
        basis.project(np.zeros(10))


def test_values_are_the_bits_of_the_axis_terms_outer_product() -> None:
    # `values` computes only the cosines; they must be the very bits `axis_terms` gives.
    basis = CosineBasis(10, (1.0, 0.6667))
    points = np.random.default_rng(3).uniform(-0.1, 1.1, (57, 2))
    cx, cy, _, _ = basis.axis_terms(points)
    assert np.array_equal(basis.values(points), (cx[:, :, None] * cy[:, None, :]) / basis.norms)
    assert np.array_equal(basis.values(points[0]), basis.values(points[:1]))
    # Every count of points (the vector loops' tails), as a c_k's plan has 2 to 33.
    rng = np.random.default_rng(4)
    for count in range(1, 41):
        some = rng.uniform(-1.0, 2.0, (count, 2))
        cx, cy, _, _ = basis.axis_terms(some)
        assert np.array_equal(basis.values(some), (cx[:, :, None] * cy[:, None, :]) / basis.norms)
