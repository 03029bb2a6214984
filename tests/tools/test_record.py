"""The run record's scoring: the summary's target follows the books by time, not by rows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from recording_shell import RecordingShell

from agents.basis import CosineBasis
from agents.roles import DEFAULT_ROLES
from swarmd.recorder import McapRecorder
from swarmd.workspace import Workspace
from tools.logs.logplot import load_swarm
from tools.logs.logplot import metric_series as plot_metric_series
from tools.logs.logplot import phase_figures as plot_phase_figures
from tools.logs.plots import phase_figures as sim_phase_figures
from tools.logs.record import RunRecord, swarm_metric_series
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import load_scenario

EVENT_AT = 12.0  # paper-combined's DD


@pytest.fixture(scope="module")
def record() -> RunRecord:
    scenario = load_scenario("paper-combined").model_copy(update={"duration": 20.0})
    return InProcessSwarm(scenario).run()


def _basis(record: RunRecord) -> CosineBasis:
    scenario = record.scenario
    workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
    return CosineBasis(scenario.k, workspace.lengths)


def _without_rows_near(record: RunRecord, t: float, ticks: int) -> RunRecord:
    """The same run with no trajectory row from any agent within `ticks` ticks of `t`."""
    dt = record.scenario.dt
    rows = [r for r in record.rows if abs(r[0] - t) > (ticks + 0.5) * dt]
    assert len(rows) < len(record.rows)
    return RunRecord(
        scenario=record.scenario,
        roles=record.roles,
        rows=rows,
        own_metric=record.own_metric,
        injected=record.injected,
        notes=record.notes,
    )


def _own_view(record: RunRecord, t: float) -> float:
    """The agents' own metric at `t`, averaged over agents (what the daemons report)."""
    values = [min(rows, key=lambda r: abs(r[0] - t))[1] for rows in record.own_metric.values()]
    return float(np.mean(values))


def test_summary_metric_follows_an_event_at_a_tick_without_rows(record: RunRecord) -> None:
    basis = _basis(record)
    full = swarm_metric_series(record, basis, dict(DEFAULT_ROLES))
    gappy = swarm_metric_series(_without_rows_near(record, EVENT_AT, 0), basis, dict(DEFAULT_ROLES))
    end = record.scenario.duration
    own = _own_view(record, end)
    assert gappy["metric"][-1] == pytest.approx(full["metric"][-1], rel=0.05)
    assert gappy["metric"][-1] == pytest.approx(own, rel=0.25)
    # Against the target before the event, the swarm would score far from its own view.
    before = swarm_metric_series(
        RunRecord(scenario=record.scenario, roles=record.roles, rows=record.rows),
        basis,
        dict(DEFAULT_ROLES),
    )
    assert abs(before["metric"][-1] - own) > 0.25 * own
    # The series still covers the event's tick, though no row landed on it.
    assert np.any(np.isclose(gappy["t"], EVENT_AT))


def test_phase_figures_agree_with_swarmctl_plot(tmp_path: Path) -> None:
    """`swarmctl sim`'s figures and `swarmctl plot` of the same run's logs: same
    reconstruction per phase, same agents counted under the metric."""
    scenario = load_scenario("paper-combined").model_copy(update={"duration": 20.0})
    swarm = InProcessSwarm(scenario)
    clock = {"now": 0}
    recorders = {}
    for agent, core in list(swarm.cores.items()):
        recorder = McapRecorder(
            tmp_path / "logs", core, flush_interval=0.0, clock=lambda: clock["now"]
        )
        recorders[agent] = recorder
        swarm.cores[agent] = RecordingShell(core, recorder)  # type: ignore[assignment]
    for vehicle in swarm.vehicles.values():
        read = vehicle.read

        def timed(now: float, read: Any = read) -> Any:
            clock["now"] = round(now * 1e9)  # the sim's time is the log's time
            return read(now)

        vehicle.read = timed  # type: ignore[method-assign]
    record = swarm.run()
    for recorder in recorders.values():
        recorder.close()

    basis = _basis(record)
    series = swarm_metric_series(record, basis, dict(DEFAULT_ROLES))
    simulated = [
        p
        for p in sim_phase_figures(record, basis, dict(DEFAULT_ROLES), series)
        if p.t0 < scenario.duration
    ]
    logged = plot_phase_figures(load_swarm([tmp_path / "logs"]))
    assert len(simulated) == 2
    assert len(logged) == len(simulated)
    for sim_phase, log_phase in zip(simulated, logged, strict=True):
        assert sim_phase.t0 == pytest.approx(log_phase.t0, abs=0.1)
        difference = np.linalg.norm(sim_phase.reconstruction - log_phase.reconstruction)
        assert difference < 0.1 * np.linalg.norm(log_phase.reconstruction), sim_phase.name
        assert set(sim_phase.trajectories) == set(log_phase.trajectories)
    _, _, counted = plot_metric_series(load_swarm([tmp_path / "logs"]))
    assert set(counted[counted > 0]) == set(series["agents"]) == {6}
