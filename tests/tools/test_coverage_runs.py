"""tools.bench.coverage_runs: densified paths and the refusal of non-benchmark runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tools.bench.coverage_metric import IndependentMetric
from tools.bench.coverage_runs import densify, main, score_run


def test_densify_keeps_the_samples_and_fills_straight_lines() -> None:
    path = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.2]])
    dense = densify(path, 4)
    assert dense.shape == (9, 2)
    np.testing.assert_allclose(dense[::4], path)
    np.testing.assert_allclose(dense[1], [0.025, 0.0])
    np.testing.assert_allclose(dense[6], [0.1, 0.1])
    with pytest.raises(ValueError, match="need >= 2 samples"):
        densify(path[:1])


def test_a_run_of_another_scenario_is_refused(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text(
        json.dumps({"scenario": "paper-ee-dd", "dt": 0.1, "duration": 1.0, "seed": 0})
    )
    with pytest.raises(ValueError, match="not a benchmark target"):
        score_run(tmp_path, IndependentMetric())
    assert main([str(tmp_path)]) == 2
