"""Real daemons in Linux network namespaces under partitions, one-way loss, flaps, kill -9.

Each test plays a short scenario through `tools.partition.harness` (one namespace per daemon,
a bridge in a hub namespace, packet filters for the faults) and checks the promises of
issue #5 on the harness's report. Needs root and network namespaces: without them the tests
skip, except under CI=true, where they fail.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from tools.partition.harness import Harness
from tools.partition.netns import cleanup_leftovers, list_namespaces, missing_requirements
from tools.partition.report import analyze, failures, format_report
from tools.partition.scenario import Scenario, Step, load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.netns]


@pytest.fixture(autouse=True)
def netns_available() -> None:
    problem = missing_requirements()
    if problem is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the partition tests: {problem}")
    pytest.skip(problem)


def play(scenario: Scenario, root: Path) -> tuple[dict[str, Any], Harness]:
    harness = Harness(scenario, root)
    try:
        harness.start()
        harness.run()
        result = analyze(harness)
    finally:
        harness.close()
    run_id = harness.network.run_id if harness.network else "?"
    assert not [n for n in list_namespaces() if n.startswith(run_id)], "namespaces left behind"
    print(format_report(result))
    return result, harness


def step(result: dict[str, Any], do: str, index: int = 0) -> dict[str, Any]:
    return [s for s in result["steps"] if s["do"] == do][index]


def explain(result: dict[str, Any], harness: Harness) -> str:
    return f"{failures(result)}\n{format_report(result)}\n{harness.logs()}"


def common_promises(result: dict[str, Any], harness: Harness) -> None:
    why = explain(result, harness)
    assert result["crashes"] == {}, why
    assert result["stores"]["events_lost"] == 0, why
    assert result["stores"]["commands_lost"] == 0, why
    assert result["stores"]["undecodable"] == {}, why
    for agent, info in result["health"].items():
        assert info["max_lag_s"] < 1.0, f"{agent} stalled\n{why}"
    half = result["half_connected"]
    assert half["over_limit"] == [] and half["stuck"] == [], why


@pytest.mark.xfail(
    reason="zenoh 1.10 (universal transport, every daemon dialling every other): a black-holed "
    "peer stalls the whole session for 5-10 s, so what an operator puts during the split is "
    "lost and the heal takes ~4 s; see tools/partition/scenarios/split-heal-lowlatency.toml",
    strict=False,
)
def test_split_each_side_covers_and_heals(tmp_path: Path) -> None:
    scenario = load_scenario("split-heal")
    result, harness = play(scenario, tmp_path)
    why = explain(result, harness)
    split = step(result, "split")
    limit = scenario.peer_timeout_s + scenario.lease_ms / 1000 + 1.0
    assert split["took_s"]["separated"] is not None, why
    assert split["took_s"]["separated"] <= limit, why
    sides = {"a1": {"a2"}, "a2": {"a1"}, "a3": {"a4"}, "a4": {"a3"}}
    for agent, cov in split["coverage"].items():
        # Each side keeps covering on its own: ticking, counting only its side, a finite
        # metric of its own view.
        assert cov["tick_rate_hz"] >= 0.8 * scenario.rate_hz, why
        assert set(cov["counted_last"]) <= sides[agent], why
        assert cov["finite"] and cov["metric_last"] < 10 * max(cov["metric_first"], 0.1), why
    # What was found on one side during the split reached that side at once ...
    assert step(result, "event")["took_s"]["events"] is not None, why
    assert step(result, "command")["took_s"]["commands"] is not None, why
    # ... and everyone within 2 s of the heal.
    heal = step(result, "heal")["took_s"]
    assert heal["joined"] is not None, why
    assert heal["events"] is not None and heal["events"] <= 2.0, why
    assert heal["commands"] is not None and heal["commands"] <= 2.0, why
    common_promises(result, harness)


def test_one_way_loss_and_flapping_link_leave_no_half_connection(tmp_path: Path) -> None:
    scenario = load_scenario("oneway").model_copy(update={"duration": 24.0})
    scenario = scenario.with_steps(
        [
            Step(at=15.0, do="flap", agent="a1", period_s=2.0, down_s=1.0),
            Step(at=21.0, do="heal"),
        ],
        duration=24.0,
    )
    result, harness = play(scenario, tmp_path)
    why = explain(result, harness)
    for index in range(2):
        oneway = step(result, "oneway", index)
        assert oneway["took_s"]["separated"] is not None, why
    for index in range(3):
        assert step(result, "heal", index)["took_s"]["joined"] is not None, why
    common_promises(result, harness)


def test_kill_restart_restores_the_store_and_rejoins(tmp_path: Path) -> None:
    scenario = load_scenario("kill-restart")
    result, harness = play(scenario, tmp_path)
    why = explain(result, harness)
    kill = step(result, "kill")["took_s"]["separated"]
    assert kill is not None and kill <= scenario.peer_timeout_s + 0.5, why
    restart = step(result, "restart")["took_s"]
    assert restart["joined"] is not None and restart["joined"] <= 10.0, why
    assert restart["events"] is not None, why
    log = harness.daemons["a3"].log_text()
    assert "restored 1 events" in log, why
    store = {s.agent: s for s in harness.stores}["a3"]
    assert sorted(store.events) == ["dd-before", "ee-while-down"], why
    common_promises(result, harness)


def test_cleanup_removes_a_crashed_runs_namespaces(tmp_path: Path) -> None:
    from tools.partition.netns import Network

    network = Network(["x1", "x2"], run_id="swp-999999999-dead")
    network.setup()
    assert any(n.startswith("swp-999999999-dead") for n in list_namespaces())
    removed = cleanup_leftovers()
    assert sorted(removed) == sorted(network.created)
    assert not any(n.startswith("swp-999999999-dead") for n in list_namespaces())
