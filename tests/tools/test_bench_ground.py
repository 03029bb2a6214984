"""The ground benchmark's zero counts on a short in-process run, and its DD timing sums."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tools.bench.ground import (
    DD_FIELD_M,
    GroundResult,
    _stationary_episodes,
    _still_starts,
    explain_run,
    ground_run,
    halving_time,
)
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import AgentSpec, DynamicsSpec, Scenario, Step, SwarmSpec, WorkspaceSpec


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


def test_explain_finds_the_episodes_the_bench_counts() -> None:
    moving = np.stack([np.linspace(0, 10, 200), np.zeros(200)], axis=1)
    stand = np.repeat(moving[49:50], 80, axis=0)
    twice = np.vstack([moving[:50], stand, moving[50:120], moving[119:120].repeat(70, 0)])
    starts = _still_starts(twice, 0.1)
    assert len(starts) == _stationary_episodes(twice, 0.1) == 2
    # From the first sample within STATIONARY_M (0.25 m) of where the robot stopped.
    assert (
        np.linalg.norm(twice[starts[0]] - twice[49])
        < 0.25
        <= np.linalg.norm(twice[starts[0] - 1] - twice[49])
    )


def test_explain_prints_a_run_it_was_asked_about() -> None:
    # 2 rovers, 2 s: no episode, no close pair, only the heading (the planner's trace is on).
    assert explain_run((0, True, 2, 2.0, 1.5)) == ["seed 0 with zones, 2 s"]


def test_halving_time_reads_the_first_full_window() -> None:
    sliding = np.concatenate([np.full(150, 0.1), np.full(200, 0.04)])
    assert halving_time(sliding, 0.1, 0.1) == pytest.approx(15.1)
    assert halving_time(np.full(300, 0.1), 0.1, 0.1) == math.inf


def _dd_tracks(keep_out: float, seconds: float) -> np.ndarray:
    """3 rovers at 1 m/s in the 25 m field, their planners on; a DD lands on the first of
    them at 1 s. -> (N, T, 2) workspace units."""
    scale = 1.0 / DD_FIELD_M
    scenario = Scenario(
        name="dd-keep-out",
        duration=seconds,
        seed=3,
        workspace=WorkspaceSpec(width=DD_FIELD_M, height=DD_FIELD_M),
        swarm=SwarmSpec(
            count=0, dynamics=DynamicsSpec(model="unicycle", speed=scale, turn_rate=0.8)
        ),
        agents=(
            AgentSpec(id="r1", start=(0.5, 0.5), heading=0.0),
            AgentSpec(id="r2", start=(0.75, 0.5), heading=math.pi),
            AgentSpec(id="r3", start=(0.5, 0.2), heading=0.5 * math.pi),
        ),
        timeline=(
            Step(at=1.0, do="event", id="dd1", kind="dd", position=(0.5, 0.5), sigma=(0.01, 0.01)),
        ),
    )
    overrides = {"local_planner": True, "dd_keep_out_sigmas": keep_out}
    record = InProcessSwarm(scenario, overrides=overrides).run()
    return np.stack([t[:, 1:3] for t in record.trajectories().values()])


def test_a_dd_keep_out_empties_its_circle_and_nobody_comes_back() -> None:
    # The keep-out: 1.5 standard deviations (0.15 units, 3.75 m). The rover under the DD
    # drives out (3.75 m at 1 m/s, and a turn), then no rover's centre comes in again.
    tracks = _dd_tracks(1.5, 40.0)
    from_dd = np.linalg.norm(tracks - 0.5, axis=-1)  # (N, T)
    out_by = round(9.0 / 0.1)
    assert np.min(from_dd[:, out_by:]) >= 0.15
    assert from_dd[0, 10] < 0.1  # the first rover was well inside when the DD landed
