"""The planner's geometry: each rollout's least clearance to a zone, against every point's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.planner_geometry import (
    disc_clearances,
    disc_gaps,
    least_clearances,
    polygon_signed_distance,
)


def _world(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A star-shaped polygon (often not convex) and rows of random-walk points round it."""
    vertices = int(rng.integers(3, 17))
    angles = np.sort(rng.uniform(0.0, 2.0 * math.pi, vertices))
    radii = rng.uniform(0.02, 0.3, vertices)
    centre = rng.uniform(0.2, 0.8, 2)
    polygon = centre + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    rows, points = int(rng.integers(1, 40)), int(rng.integers(1, 25))
    start = rng.uniform(0.0, 1.0, (rows, 1, 2))
    walk = start + np.cumsum(rng.normal(0.0, 0.02, (rows, points, 2)), axis=1)
    return walk[..., 0].copy(), walk[..., 1].copy(), polygon, float(rng.uniform(0.005, 0.3))


def test_each_row_gets_the_bits_of_its_least_exact_distance_or_inf_when_far() -> None:
    rng = np.random.default_rng(20261218)
    inside_rows = 0
    for _ in range(2000):
        xs, ys, polygon, beyond = _world(rng)
        every = polygon_signed_distance(np.stack([xs.ravel(), ys.ravel()], axis=1), polygon)
        least = every.reshape(xs.shape).min(axis=1)
        here = np.array([[xs[0, 0], ys[0, 0]], [0.5, 0.5]])
        got, at_here = least_clearances(xs, ys, polygon, beyond, here)
        assert np.array_equal(at_here, polygon_signed_distance(here, polygon))
        near = least < beyond
        assert np.array_equal(got[near], least[near])
        assert np.all(got[~near] >= beyond)
        inside_rows += int(np.count_nonzero(least < 0.0))
    assert inside_rows > 500  # the rows inside a polygon, where a bound is easiest to get wrong


def test_a_regular_keep_out_is_exact_from_within_and_without() -> None:
    angles = 2.0 * math.pi * (np.arange(16) + 0.5) / 16
    polygon = 0.5 + 0.1 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    xs = np.linspace(0.3, 0.7, 41)[None, :].repeat(3, axis=0)
    ys = np.array([[0.5], [0.58], [0.9]]).repeat(41, axis=1)
    got, _ = least_clearances(xs, ys, polygon, 0.2, np.zeros((0, 2)))
    every = polygon_signed_distance(np.stack([xs.ravel(), ys.ravel()], axis=1), polygon)
    assert np.array_equal(got[:2], every.reshape(3, 41).min(axis=1)[:2])
    assert got[0] < got[1] < 0.0 and got[2] == np.inf


def test_shapes_that_do_not_fit_are_refused() -> None:
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="one shape"):
        least_clearances(np.zeros((2, 3)), np.zeros((2, 4)), square, 0.1, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="polygon must have shape"):
        least_clearances(np.zeros((2, 3)), np.zeros((2, 3)), square[:2], 0.1, np.zeros((0, 2)))


def test_each_rows_least_distance_to_each_disc_or_inf_when_far() -> None:
    rng = np.random.default_rng(20261219)
    inside = 0
    for _ in range(300):
        xs, ys, _, beyond = _world(rng)
        count = int(rng.integers(1, 9))
        discs = np.column_stack(
            [
                rng.uniform(0.0, 1.0, count),
                rng.uniform(0.0, 1.0, count),
                rng.uniform(0.0, 0.3, count),
            ]
        )
        also = rng.uniform(0.0, 1.0, (5, 2))
        got, at_also = disc_clearances(xs, ys, discs, beyond, also)
        assert got.shape == (len(xs), count) and at_also.shape == (5, count)
        for index, (cx, cy, radius) in enumerate(discs):
            every = np.hypot(xs - cx, ys - cy) - radius  # (C, P), one point at a time
            least = every.min(axis=1)
            near = least < beyond
            np.testing.assert_allclose(got[near, index], least[near], rtol=0, atol=1e-12)
            assert np.all(got[~near, index] == np.inf)
            expected = np.hypot(also[:, 0] - cx, also[:, 1] - cy) - radius
            np.testing.assert_allclose(at_also[:, index], expected, rtol=0, atol=1e-12)
            assert np.array_equal(disc_gaps(also[0], discs)[index], at_also[0, index])
            inside += int(np.count_nonzero(least < 0.0))
    assert inside > 100  # rows that dip into a disc: the signed side is exercised


def test_a_disc_is_the_limit_of_its_keep_out_polygon() -> None:
    # The 16-gon the DDs were kept out by circumscribes the disc: never closer, at most
    # 2 % of the radius farther (at its corners).
    angles = 2.0 * math.pi * (np.arange(16) + 0.5) / 16
    polygon = 0.5 + 0.1 / math.cos(math.pi / 16) * np.stack(
        [np.cos(angles), np.sin(angles)], axis=1
    )
    points = np.random.default_rng(3).uniform(0.2, 0.8, (2000, 2))
    disc = disc_clearances(
        points[:, :1].T, points[:, 1:].T, np.array([[0.5, 0.5, 0.1]]), 1.0, points
    )[1][:, 0]
    of_polygon = polygon_signed_distance(points, polygon)
    assert np.all(of_polygon <= disc + 1e-12)
    assert np.all(disc - of_polygon <= 0.1 * (1.0 / math.cos(math.pi / 16) - 1.0) + 1e-12)


def test_discs_that_do_not_fit_are_refused() -> None:
    disc = np.array([[0.5, 0.5, 0.1]])
    with pytest.raises(ValueError, match="one shape"):
        disc_clearances(np.zeros((2, 3)), np.zeros((2, 4)), disc, 0.1, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="discs must have shape"):
        disc_clearances(np.zeros((2, 3)), np.zeros((2, 3)), disc[:, :2], 0.1, np.zeros((0, 2)))
