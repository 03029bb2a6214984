"""A simulated robot's default start and the loop's jitter percentile: numpy's numbers, to
the bit, without importing numpy.random or numpy.ma into the daemon."""

from __future__ import annotations

import random

import numpy as np
import pytest

from swarmd.percentile import percentile
from swarmd.sim_start import Pcg64, default_start


@pytest.mark.parametrize("seeds", [range(0, 2000), [2**32 - 1, 2**32, 2**64 + 5, 2**100 + 7]])
def test_the_draws_are_numpys_default_rng_uniform(seeds: range | list[int]) -> None:
    for seed in seeds:
        ours, numpys = Pcg64(seed), np.random.default_rng(seed)
        for _ in range(3):
            assert ours.uniform(0.1, 0.9) == numpys.uniform(0.1, 0.9), seed


def test_the_default_start_is_what_the_daemon_drew_with_numpy() -> None:
    for agent in ["r00", "r07", "a1", "robot-with-a-long-name", "x"]:
        rng = np.random.default_rng(sum(agent.encode()))
        expected = (float(rng.uniform(0.1, 0.9) * 20.0), float(rng.uniform(0.1, 0.9) * 35.5))
        assert default_start(agent, 20.0, 35.5) == expected


def test_a_negative_seed_is_refused() -> None:
    with pytest.raises(ValueError, match="seed"):
        Pcg64(-1)


def test_the_percentile_is_numpys_linear_percentile() -> None:
    draw = random.Random(17)
    for _ in range(2000):
        n = draw.randint(1, 600)
        values = [
            draw.choice(
                [draw.random() * 0.01, draw.gauss(0.0, 1e-3), 0.0, 1e-9 * draw.randint(0, 5)]
            )
            for _ in range(n)
        ]
        q = draw.choice([99.0, 50.0, 0.0, 100.0, draw.random() * 100.0])
        assert percentile(values, q) == float(np.percentile(values, q)), (n, q)


@pytest.mark.parametrize(
    ("values", "q", "match"),
    [([], 99.0, "no values"), ([1.0], 101.0, "q must"), ([1.0, float("nan")], 50.0, "NaN")],
)
def test_the_percentile_refuses_what_it_cannot_answer(
    values: list[float], q: float, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        percentile(values, q)
