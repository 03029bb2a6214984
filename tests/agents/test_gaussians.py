"""The Gauss-Legendre rule `agents.gaussians` integrates with."""

from __future__ import annotations

import numpy as np

from agents.gaussians import GL_NODES, GL_WEIGHTS


def test_the_written_out_rule_is_numpys_leggauss_16_to_the_bit() -> None:
    nodes, weights = np.polynomial.legendre.leggauss(16)
    assert GL_NODES.dtype == GL_WEIGHTS.dtype == np.float64
    assert np.array_equal(GL_NODES, nodes)
    assert np.array_equal(GL_WEIGHTS, weights)
