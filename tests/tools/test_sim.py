"""The in-process simulator and `swarmctl sim`: the same core, the daemons' message semantics."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from tools.cli import main as swarmctl
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import AgentSpec, Scenario, ScenarioError, load_scenario


def small(name: str, **update: object) -> Scenario:
    return load_scenario(name).model_copy(update=update)


def test_builtin_scenarios_load() -> None:
    for name in (
        "paper-combined",
        "paper-hetero",
        "paper-tablet",
        "paper-ee-dd",
        "uniform",
        "bimodal",
        "ee-dd",
    ):
        assert load_scenario(name).name == name


def test_unknown_and_bad_scenarios_are_clear(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[swarm]\ncount = 2\n[[timeline]]\nat = 1.0\ndo = "event"\n')
    with pytest.raises(ScenarioError, match="needs id, kind, position"):
        load_scenario(str(bad))


def test_deterministic_bit_identical() -> None:
    scenario = small("paper-tablet", duration=12.0)
    first = InProcessSwarm(scenario).run().rows
    second = InProcessSwarm(scenario).run().rows
    assert first == second
    other = InProcessSwarm(scenario.model_copy(update={"seed": 7})).run().rows
    assert other != first


def test_agents_stay_inside_and_drop_out() -> None:
    record = InProcessSwarm(small("paper-tablet", duration=50.0)).run()
    xy = np.array([(x, y) for _, _, x, y in record.rows])
    assert xy.min() >= 0.0 and xy.max() <= 1.0
    last_t = {a: max(t for t, b, *_ in record.rows if b == a) for a in record.roles}
    assert last_t["rover3"] == pytest.approx(39.9, abs=0.11)
    assert last_t["rover1"] == pytest.approx(50.0)
    # The survivors stop counting the dropped rovers within the peer timeout.
    peers = {t: n for t, _, n, _ in record.own_metric["rover1"]}
    assert peers[min(peers, key=lambda t: abs(t - 38.0))] == 3
    assert max(n for t, n in peers.items() if t > 42.0 + 1.5 + 0.3) == 1


def _share_near(
    record_rows: list[tuple[float, str, float, float]],
    agents: set[str],
    center: tuple[float, float],
    radius: float,
    after: float,
) -> float:
    pts = np.array([(x, y) for t, a, x, y in record_rows if a in agents and t >= after])
    return float(np.mean(np.hypot(pts[:, 0] - center[0], pts[:, 1] - center[1]) < radius))


def test_dd_blocker_goes_to_the_dd_explorers_avoid_it() -> None:
    record = InProcessSwarm(small("paper-hetero", duration=45.0)).run()
    uniform_share = np.pi * 0.1**2  # a disc of 1 sigma in the unit square
    explorers = {a for a, r in record.roles.items() if r == "explorer"}
    near_explorers = _share_near(record.rows, explorers, (0.6, 0.4), 0.1, after=20.0)
    near_blocker = _share_near(record.rows, {"blocker"}, (0.6, 0.4), 0.1, after=20.0)
    assert near_explorers < 0.35 * uniform_share
    assert near_blocker > 0.6


def test_ee_visited_then_avoided_after_conversion() -> None:
    record = InProcessSwarm(small("paper-ee-dd", duration=60.0)).run()
    agents = set(record.roles)
    uniform_share = np.pi * 0.1**2
    ee_phase = [r for r in record.rows if 20.0 <= r[0] < 38.0]
    dd_phase = [r for r in record.rows if r[0] >= 45.0]
    assert _share_near(ee_phase, agents, (0.6, 0.6), 0.1, 0.0) > 3 * uniform_share
    assert _share_near(dd_phase, agents, (0.6, 0.6), 0.1, 0.0) < 0.5 * uniform_share


def test_late_joiner_learns_events() -> None:
    scenario = small("ee-dd", duration=6.0)
    scenario = scenario.model_copy(
        update={"agents": (*scenario.agents, AgentSpec(id="late", join_at=3.0))}
    )
    swarm = InProcessSwarm(scenario)
    swarm.run()
    assert len(swarm.cores["late"].events) == 2


def test_sim_cli_writes_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_:
        swarmctl(["sim", "bimodal", "--agents", "3", "--duration", "5", "--out", str(out)])
    assert exit_.value.code == 0
    rows = list(csv.reader((out / "trajectories.csv").open()))
    assert rows[0] == ["t", "agent", "x", "y"]
    t0 = [r for r in rows[1:] if float(r[0]) == 0.0]
    assert len(t0) == 3
    assert len(rows) - 1 == 3 * 51
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "bimodal" and len(summary["agents"]) == 3
    assert len(summary["metric"]["t"]) == 51 and summary["final_metric"] > 0
    assert (out / "metric.png").stat().st_size > 10_000
    assert any(p.name.startswith("phase-1") for p in out.iterdir())


def test_sim_cli_mistakes(capsys: pytest.CaptureFixture[str]) -> None:
    for args, message in (
        (["sim", "nope"], "unknown scenario"),
        (["sim", "uniform", "--agents", "0"], "--agents must be >= 1"),
        (["sim", "uniform", "--dt", "5"], "--dt must be in (0, 1]"),
    ):
        with pytest.raises(SystemExit) as exit_:
            swarmctl(args)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_stalled_agent_drives_on_under_its_last_command_and_catches_up() -> None:
    from tools.sim.scenario import with_stalls

    scenario = with_stalls(load_scenario("uniform").with_agents(3), ["2:1.5:a1"])
    scenario = scenario.model_copy(update={"duration": 6.0})
    record = InProcessSwarm(scenario).run()
    path = np.array([(t, x, y) for t, a, x, y in record.rows if a == "a1"])
    assert len(path) == 61  # one row per tick, through the stall too
    during = path[(path[:, 0] >= 2.0) & (path[:, 0] <= 3.5)]
    steps = np.diff(during[:, 1:], axis=0)
    # Held: the same step every tick (but at a wall, where it is mirrored), never parked.
    same = np.all(np.isclose(np.abs(steps), np.abs(steps[0]), atol=1e-3), axis=1)
    assert np.sum(~same) <= 2
    assert np.all(np.hypot(*steps.T) > 0.05)
    assert any("a1 stalls for 1.5 s" in text for _, text in record.notes)
    with pytest.raises(ValueError, match="AT:FOR"):
        with_stalls(scenario, ["2"])
    for spec in ("2:1e9", "2:nan", "1e300:1", "2:-1"):
        with pytest.raises(ValueError, match=spec.replace("+", r"\+")):
            with_stalls(scenario, [spec])
