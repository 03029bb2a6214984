"""The peer table's admission of a c_k: every bound on the coefficients, checked in one pass."""

from __future__ import annotations

import numpy as np
import pytest

from swarmd.peers import PeerTable


@pytest.mark.parametrize("bound", [float("inf"), 10.0])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_coefficient_that_is_not_finite_is_refused_whatever_the_bound(
    bound: float, bad: float
) -> None:
    table = PeerTable("a1", timeout=5.0, k=3, coefficient_bound=bound)
    c = np.ones((3, 3))
    c[1, 2] = bad
    assert table.accept_ck("a2", 0, 0.0, 1.0, c, 0.0) == "coefficients_out_of_bounds"
    assert len(table) == 0  # refused before anything changed


def test_the_bound_is_on_the_magnitude_and_inclusive() -> None:
    table = PeerTable("a1", timeout=5.0, k=2, coefficient_bound=2.0)
    assert table.accept_ck("a2", 0, 0.0, 1.0, np.full((2, 2), -2.0), 0.0) is None
    over = np.array([[0.0, 0.0], [-2.0000001, 0.0]])
    assert table.accept_ck("a3", 0, 0.0, 1.0, over, 0.0) == "coefficients_out_of_bounds"
