"""The ground benchmark's zero counts on a short in-process run, and its DD timing sums."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.bench.ground import GroundResult, _stationary_episodes, ground_run, halving_time


@pytest.fixture(scope="module")
def short_run() -> GroundResult:
    # 12 rovers at 1.5 m/s, two zones, 40 s: the benchmark's setting, shorter.
    return ground_run((1, True, 12, 40.0, 1.5))


def test_short_run_never_enters_a_zone_leaves_the_field_or_crowds(short_run: GroundResult) -> None:
    assert short_run.zone_entries == 0
    assert short_run.body_zone_entries == 0
    assert short_run.close_pairs == 0
    assert short_run.outside == 0 and short_run.body_outside == 0
    assert short_run.interventions > 0  # the planner did act: the run is not trivially clear
    assert math.isfinite(short_run.metric_free)


def test_short_run_has_no_robot_standing_still(short_run: GroundResult) -> None:
    assert short_run.stationary == 0


def test_stationary_episodes_counts_a_robot_that_stands() -> None:
    moving = np.stack([np.linspace(0, 10, 200), np.zeros(200)], axis=1)
    assert _stationary_episodes(moving, 0.1) == 0
    standing = np.vstack([moving[:50], np.repeat(moving[49:50], 80, axis=0), moving[50:] + 0.0])
    assert _stationary_episodes(standing, 0.1) == 1


def test_halving_time_reads_the_first_full_window() -> None:
    sliding = np.concatenate([np.full(150, 0.1), np.full(200, 0.04)])
    assert halving_time(sliding, 0.1, 0.1) == pytest.approx(15.1)
    assert halving_time(np.full(300, 0.1), 0.1, 0.1) == math.inf
