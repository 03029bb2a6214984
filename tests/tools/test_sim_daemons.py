"""`swarmctl sim --daemons`: real daemons over Zenoh; the outputs are those of the in-process run.

One short run (3 daemons, an event at a tick, a drop and a restart) checks what the main job
promises: one row per agent per tick in `trajectories.csv`, and a summary metric that agrees
with the daemons' own view of the swarm.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from builders import agent_state, loop_stats

from protocol.models import AgentState
from tools.cli import main as swarmctl
from tools.sim import launcher
from tools.sim.tracks import GAP_S, Tracks

DT = 0.1
MEMORY_S = 2.0
START_TIMEOUT_S = 240.0
DURATION = 10.0
SCENARIO = f"""
name = "daemons-rows"
description = "3 daemons; an EE at a tick; a3 dropped and restarted"
duration = {DURATION}
memory = {MEMORY_S}  # short: the daemons' statistics from before t = 0 are forgotten by the end

[swarm]
count = 3
dynamics = {{ model = "single_integrator", speed = 0.5 }}

[[timeline]]
at = 3.0
do = "event"
id = "ee1"
kind = "ee"
position = [0.7, 0.3]

[[timeline]]
at = 4.0
do = "drop"
agent = "a3"

[[timeline]]
at = 5.0
do = "join"
agent = "a3"
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    root = tmp_path_factory.mktemp("daemons-run")
    scenario = root / "daemons-rows.toml"
    scenario.write_text(SCENARIO)
    out = root / "run"
    stderr = io.StringIO()
    with (
        pytest.MonkeyPatch.context() as patch,
        pytest.raises(SystemExit) as exit_,
        contextlib.redirect_stderr(stderr),
    ):
        # A deadline, not an expectation: at load 30 on 2 cores three daemons took more
        # than the launcher's 60 s to publish a first state.
        patch.setattr(launcher, "READY_TIMEOUT_S", START_TIMEOUT_S)
        swarmctl(["sim", str(scenario), "--daemons", "--out", str(out), "--no-figures"])
    assert exit_.value.code == 0, stderr.getvalue()
    return out, json.loads((out / "summary.json").read_text()), stderr.getvalue()


@pytest.mark.slow
def test_one_row_per_agent_per_tick(run: tuple[Path, dict[str, Any], str]) -> None:
    out, summary, _ = run
    rows = list(csv.DictReader((out / "trajectories.csv").open()))
    ticks = round(DURATION / DT) + 1
    per_agent = Counter(r["agent"] for r in rows)
    assert per_agent["a1"] == per_agent["a2"] == ticks
    # Every tick of the run has a row from each agent that was up.
    keys = [(round(float(r["t"]) / DT), r["agent"]) for r in rows]
    assert len(keys) == len(set(keys)), "one row per agent per tick, never two"
    a3 = sorted(t for t, agent in keys if agent == "a3")
    # a3 is down from its drop (4.0 s) to its restart (5.0 s, plus its boot): no rows there;
    # before and after, one per tick, up to the end.
    assert not [t for t in a3 if 4.3 / DT < t < 5.1 / DT]
    assert set(range(round(3.8 / DT) + 1)) <= set(a3)
    back = [t for t in a3 if t > 5.0 / DT]
    assert back and back == list(range(back[0], ticks)), a3
    assert summary["metric"]["t"][0] == 0.0 and summary["metric"]["t"][-1] == DURATION


@pytest.mark.slow
def test_summary_metric_agrees_with_the_daemons_own_view(
    run: tuple[Path, dict[str, Any], str],
) -> None:
    _, summary, _ = run
    assert summary["final_states"]["a1"]["events_known"] == 1
    # A daemon's own view is a time average over its own ticks: only one that has ticked
    # for a memory window since it (re)started has one of this run. The restarted a3 does not
    # always: on a loaded machine it came back for 0 to 19 ticks, and one that had not ticked
    # yet put its first-tick view into the mean (ratio 0.02 printed). a1 and a2 always must.
    window = MEMORY_S / summary["dt"]
    ticks = {a: f["ticks"] for a, f in summary["final_states"].items()}
    own = [v["final_metric"] for a, v in summary["own_view"].items() if ticks[a] >= window]
    assert ticks["a1"] >= window and ticks["a2"] >= window, ticks
    # Not equal: each daemon pools its peers' c_k as they last arrived (stale by up to a
    # publish period) and its own statistics from before t = 0; the summary recomputes them
    # from the trajectories. The same order of magnitude (the bug this guards gave 45x; a
    # loaded machine, whose daemons tick late, was measured at 3.3x).
    ratio = summary["final_metric"] / (sum(own) / len(own))
    print(f"summary/own-view metric ratio={ratio:.2f} over {len(own)} views, ticks {ticks}")
    assert 1 / 10 < ratio < 10, (summary["final_metric"], own, ticks)


@pytest.mark.slow
def test_progress_and_endpoints_in_a_log(run: tuple[Path, dict[str, Any], str]) -> None:
    _, _, stderr = run
    lines = stderr.splitlines()
    # The endpoints first, so that a user can connect while it runs ...
    assert re.search(r"3 daemons of swarm 'sim' on a1 tcp/127\.0\.0\.1:\d+, a2 ", lines[0])
    assert re.match(r"while it runs: swarmctl watch --swarm sim --connect tcp/127", lines[1])
    # ... then, not on a terminal, a plain line every 10 s of run time (no escape codes).
    progress = [line for line in lines if line.startswith("daemons-rows: t ")]
    assert len(progress) == 2, stderr
    assert re.search(r"agents \d/3  metric ", progress[0]), progress[0]
    assert progress[-1].startswith(f"daemons-rows: t {DURATION:5.1f}/")
    assert "events+commands 1" in progress[-1]
    assert any("a3 drops (SIGKILL)" in line for line in lines)
    assert "\x1b[" not in stderr


def _state(agent: str, t: float, x: float) -> AgentState:
    return agent_state(
        agent,
        seq=round(t * 10),
        time=1000.0 + t,
        position=(x, 0.5),
        loop=loop_stats(ticks=0, jitter_ms_p99=0, last_tick_ms=0),
        phi_revision=0,
    )


def test_tracks_place_jittered_states_on_every_tick() -> None:
    tracks = Tracks(t0_wall=1000.0)
    # A daemon ticking at 10 Hz with phase 0.05 s and jitter, a state lost, one doubled,
    # then down from 2.0 s to 3.5 s.
    jitter = [0.0, 0.012, -0.004, 0.02, 0.0, -0.01, 0.015, 0.0, 0.003, -0.008]
    for n in range(40):
        t = 0.05 + n * DT + jitter[n % 10]
        if n == 7 or 2.0 < t < 3.5:
            continue
        tracks.add(_state("a", t, x=t / 10))
        if n == 9:
            tracks.add(_state("a", t, x=t / 10))
    rows = tracks.rows(DT, 4.0)
    ticks = [tick for tick, *_ in rows]
    assert len(ticks) == len(set(ticks))
    # Up to the last state before the outage (1.94 s) and from the first after it (3.54 s),
    # each within half a tick.
    up = set(range(0, 20)) | set(range(35, 40))
    assert set(ticks) == up
    for tick, _, x, _, _ in rows:
        if 1 <= tick <= 19:
            assert x == pytest.approx(tick * DT / 10, abs=0.003)
    assert GAP_S < 1.5
    with pytest.raises(ValueError, match="dt must be > 0"):
        tracks.rows(0.0, 4.0)


def test_tracks_interpolate_a_stall_but_not_a_kill() -> None:
    # Known breaks: a 2-s stall (no states, no kill) is interpolated across; a kill at 5 s
    # and a restart at 6 s leave the daemon down between its last and first states.
    tracks = Tracks(t0_wall=1000.0, breaks={})
    for n in range(80):
        t = 0.05 + n * DT
        if 1.0 < t < 3.0 or 5.0 < t < 6.5:
            continue
        tracks.add(_state("a", t, x=t / 10))
    tracks.add_break("a", 5.0)
    tracks.add_break("a", 6.0)
    rows = tracks.rows(DT, 8.0)
    ticks = {tick for tick, *_ in rows}
    assert set(range(0, 50)) <= ticks  # through the stall, up to the last state before 5 s
    assert not ticks & set(range(51, 65))  # down from the kill to the first state after
    assert set(range(66, 81)) <= ticks
    for tick, _, x, _, _ in rows:
        if 11 <= tick <= 29:
            assert x == pytest.approx(tick * DT / 10, abs=1e-9)
    # Without recorded breaks the same stall counts as down (GAP_S).
    legacy = Tracks(t0_wall=1000.0, states=tracks.states)
    assert not {tick for tick, *_ in legacy.rows(DT, 8.0)} & set(range(12, 29))


def test_tracks_write_every_state_at_its_own_time(tmp_path: Path) -> None:
    tracks = Tracks(t0_wall=1000.0)
    for t in (0.03, 0.13, 0.13, 0.24):
        tracks.add(_state("b", t, x=t))
    tracks.add(_state("a", 0.07, x=0.5))
    tracks.write_states(tmp_path / "states.csv")
    rows = list(csv.DictReader((tmp_path / "states.csv").open()))
    assert [(r["agent"], float(r["t"])) for r in rows] == [
        ("a", 0.07),
        ("b", 0.03),
        ("b", 0.13),
        ("b", 0.24),
    ]
    assert float(rows[1]["x"]) == pytest.approx(0.03)


def test_tracks_hold_a_running_daemon_before_its_first_and_after_its_last_state() -> None:
    """Every tick of a running daemon has a row, even when its first state came after t = 0
    or its last states never reached the launcher; a killed one has none until it restarts."""
    tracks = Tracks(t0_wall=1000.0, breaks={})
    for n in range(5, 30):  # states from 0.53 s to 2.93 s of a 4-s run
        tracks.add(_state("a", 0.03 + n * DT, x=0.5))
    for n in range(0, 20):  # b killed at 2.0 s and never restarted
        tracks.add(_state("b", 0.03 + n * DT, x=0.2))
    tracks.add_break("b", 2.0)
    rows = tracks.rows(DT, 4.0)
    a_ticks = {tick for tick, agent, *_ in rows if agent == "a"}
    b_ticks = {tick for tick, agent, *_ in rows if agent == "b"}
    assert a_ticks == set(range(41))
    assert all(x == 0.5 for _, agent, x, *_ in rows if agent == "a")
    assert b_ticks == set(range(20))


def test_mavlink_rovers_get_a_drivable_field_at_rover_speed(tmp_path: Path) -> None:
    # The unit field at 2 m/s was a 2 m field: every rover tripped its fence. It is at least
    # ROVER_FIELD_MIN_M now, the rovers no faster than ROVER_SPEED_MPS; a scenario whose
    # speed already stretches it further (tools.bench.ground_mavlink's) is unchanged.
    from tools.bench.ground_mavlink import rover_scenario
    from tools.sim.inprocess import resolve_agents
    from tools.sim.launcher import (
        ROVER_FIELD_MIN_M,
        ROVER_SPEED_MPS,
        daemon_config,
        field_scale,
    )
    from tools.sim.scenario import load_scenario

    def config(scenario: Any) -> dict[str, Any]:
        stretch = field_scale(scenario, "mavlink")
        agent = resolve_agents(scenario)[0]
        return daemon_config(scenario, agent, 7447, [], tmp_path, "sim", "mavlink", 14550, stretch)

    uniform = config(load_scenario("uniform"))
    assert uniform["workspace"]["width_m"] >= ROVER_FIELD_MIN_M
    assert uniform["dynamics"]["max_speed_mps"] == pytest.approx(ROVER_SPEED_MPS)
    rover = config(rover_scenario(0, 3, 120.0))
    assert rover["workspace"]["width_m"] == pytest.approx(50.0)
    assert rover["dynamics"]["max_speed_mps"] == pytest.approx(ROVER_SPEED_MPS)
    assert field_scale(load_scenario("uniform"), "sim") == 1.0
