"""agents.stats: running and batch time averages, memory, combination, the ergodic metric."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.basis import CosineBasis, ergodic_metric
from agents.stats import TimeAverage, batch_time_average, combine
from agents.targets import Target, bimodal_target, ee_dd_target, uniform_target

BASIS = CosineBasis(8, (1.0, 0.7))
trajectories = arrays(
    np.float64, st.tuples(st.integers(2, 40), st.just(2)), elements=st.floats(0.0, 0.7)
)


@settings(max_examples=40, deadline=None)
@given(positions=trajectories, dt=st.floats(1e-3, 2.0))
def test_running_average_equals_batch(positions: np.ndarray, dt: float) -> None:
    average = TimeAverage(BASIS)
    average.start(positions[0])
    for p in positions[1:]:
        average.add(p, dt)
    assert average.weight == pytest.approx(dt * (len(positions) - 1), rel=1e-12)
    np.testing.assert_allclose(
        average.coefficients(), batch_time_average(BASIS, positions, dt), rtol=0, atol=1e-12
    )


@settings(max_examples=40, deadline=None)
@given(
    positions=trajectories,
    seed=st.integers(0, 2**32 - 1),
    memory=st.floats(0.05, 50.0),
)
def test_memory_is_an_exponentially_weighted_sum(
    positions: np.ndarray, seed: int, memory: float
) -> None:
    dts = np.random.default_rng(seed).uniform(0.0, 1.0, len(positions) - 1)
    average = TimeAverage(BASIS, memory=memory)
    average.start(positions[0])
    for p, dt in zip(positions[1:], dts, strict=True):
        average.add(p, float(dt))
    # explicit: segment n (ending at t_n) counts exp(-(t_end - t_n) / memory)
    values = BASIS.values(positions)
    ends = np.cumsum(dts)
    decay = np.exp(-(ends[-1] - ends) / memory)
    segments = 0.5 * dts[:, None, None] * (values[:-1] + values[1:])
    integral = np.tensordot(decay, segments, axes=1)
    weight = float(decay @ dts)
    assert average.weight == pytest.approx(weight, rel=1e-12, abs=1e-300)
    assert average.weight <= (memory + dts.max()) * (1 + 1e-12)  # ~ memory at small dt
    if weight > 1e-9:
        np.testing.assert_allclose(average.coefficients(), integral / weight, atol=1e-10)


def test_no_time_gives_the_current_position() -> None:
    average = TimeAverage(BASIS)
    assert not average.started
    np.testing.assert_array_equal(average.coefficients(), np.zeros(BASIS.shape))
    average.start([0.2, 0.3])
    assert average.started and average.weight == 0.0
    np.testing.assert_allclose(average.coefficients(), BASIS.values([[0.2, 0.3]])[0])


def test_restore_continues_the_average() -> None:
    rng = np.random.default_rng(0)
    positions = rng.uniform(0, 0.7, (30, 2))
    whole = batch_time_average(BASIS, positions, 0.1)
    first = batch_time_average(BASIS, positions[:11], 0.1)
    resumed = TimeAverage(BASIS)
    resumed.restore(first, 1.0, positions[10])
    for p in positions[11:]:
        resumed.add(p, 0.1)
    np.testing.assert_allclose(resumed.coefficients(), whole, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(positions=arrays(np.float64, (20, 2), elements=st.floats(0.0, 0.7)), cut=st.integers(1, 18))
def test_combine_weights_by_time(positions: np.ndarray, cut: int) -> None:
    # the halves of one trajectory (sharing the cut point) combine to the whole
    dt = 0.25
    head = batch_time_average(BASIS, positions[: cut + 1], dt)
    tail = batch_time_average(BASIS, positions[cut:], dt)
    c, total = combine([(head, cut * dt), (tail, (19 - cut) * dt)])
    assert total == pytest.approx(19 * dt)
    np.testing.assert_allclose(c, batch_time_average(BASIS, positions, dt), atol=1e-12)


def test_combine_explicit_and_edge_cases() -> None:
    a, b = np.ones(BASIS.shape), np.zeros(BASIS.shape)
    c, total = combine([(a, 3.0), (b, 1.0)])
    np.testing.assert_allclose(c, 0.75 * a)
    assert total == 4.0
    c, total = combine([(a, 0.0), (b, 2.0)])  # a late joiner with no time yet counts nothing
    np.testing.assert_array_equal(c, b)
    c, total = combine([(a, 0.0), (b, 0.0)])
    np.testing.assert_allclose(c, 0.5 * a)
    assert total == 0.0
    with pytest.raises(ValueError, match="at least one part"):
        combine([])
    with pytest.raises(ValueError, match="weights must be finite and >= 0"):
        combine([(a, -1.0)])
    with pytest.raises(ValueError, match="weights must be finite and >= 0"):
        combine([(a, math.nan)])


def sample_density(target: Target, basis: CosineBasis, n: int, seed: int) -> np.ndarray:
    """n i.i.d. points (n, 2) from the target: a cell by its mass, then uniform within it."""
    rng = np.random.default_rng(seed)
    density = target.density(basis, 400)
    gx, gy = basis.grid_axes(400)
    cells = rng.choice(density.size, size=n, p=(density / density.sum()).ravel())
    i, j = np.unravel_index(cells, density.shape)
    dx, dy = basis.lengths[0] / gx.size, basis.lengths[1] / gy.size
    return np.stack(
        [gx[i] + (rng.random(n) - 0.5) * dx, gy[j] + (rng.random(n) - 0.5) * dy], axis=1
    )


@pytest.mark.parametrize("target", [uniform_target(), bimodal_target(), ee_dd_target()])
def test_metric_small_for_samples_from_the_target_and_large_when_parked(target: Target) -> None:
    basis = CosineBasis(10)
    phik = target.coefficients(basis)
    ck = batch_time_average(basis, sample_density(target, basis, 20000, seed=1), 0.1)
    sampled = ergodic_metric(basis, ck, phik)
    parked = ergodic_metric(basis, batch_time_average(basis, [[0.05, 0.95]] * 10, 0.1), phik)
    assert sampled < 5e-4  # ~ sum_k Lambda_k Var(F_k) / n
    assert parked > 1.0
    assert parked > 1000 * sampled


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="memory must be a positive number of seconds"):
        TimeAverage(BASIS, memory=0.0)
    average = TimeAverage(BASIS)
    average.start([0.1, 0.1])
    with pytest.raises(ValueError, match="dt must be a finite number >= 0"):
        average.add([0.2, 0.2], -0.1)
    with pytest.raises(ValueError, match="points must be finite"):
        average.add([math.nan, 0.2], 0.1)
    with pytest.raises(ValueError, match="need at least 2 positions"):
        batch_time_average(BASIS, [[0.1, 0.1]], 0.1)
    with pytest.raises(ValueError, match="dt must be a finite number > 0"):
        batch_time_average(BASIS, [[0.1, 0.1], [0.2, 0.2]], 0.0)
    with pytest.raises(ValueError, match=r"coefficients must have shape \(8, 8\)"):
        average.restore(np.zeros((3, 3)), 1.0, [0.1, 0.1])
    with pytest.raises(ValueError, match="weight must be a finite number >= 0"):
        average.restore(np.zeros((8, 8)), -1.0, [0.1, 0.1])
