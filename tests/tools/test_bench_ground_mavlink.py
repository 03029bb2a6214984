"""`tools.bench.ground_mavlink`: the scoring, the repeats, and the MAVLink rover's replica."""

from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from agents.dynamics import Unicycle
from swarmd.config import DaemonConfig
from swarmd.settings import CoreSettings
from swarmd.vehicle.base import VehicleCommand
from swarmd.vehicle.model import VehicleModel
from swarmd.workspace import Workspace
from tools.bench import ground_mavlink as gm
from tools.bench.coverage_metric import IndependentMetric, oracle_smc
from tools.mavsim.config import SimConfig
from tools.mavsim.replica import RoverReplica
from tools.sim.inprocess import resolve_agents
from tools.sim.launcher import daemon_config, field_scale


def _write(path: Path, paths: list[np.ndarray], dt: float) -> None:
    with path.open("w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "agent", "x", "y"])
        for i, p in enumerate(paths):
            for tick, (x, y) in enumerate(p):
                writer.writerow([f"{tick * dt:.3f}", f"a{i + 1}", f"{x:.9f}", f"{y:.9f}"])


def test_the_oracle_starts_where_the_run_starts(tmp_path: Path) -> None:
    # A MAVLink rover whose daemon came up first has driven a little by t = 0: the oracle is
    # given the run's own starts (its first rows), not the scenario's. The oracle's own
    # paths from those starts then score exactly 1 (the old code started the oracle at the
    # scenario's starts, and scored it against itself at some other ratio).
    scenario = gm.rover_scenario(0, 3, 20.0)
    metric = IndependentMetric()
    planned = np.array([a.start for a in resolve_agents(scenario)])
    moved = np.clip(planned + np.array([[0.05, -0.04], [0.06, 0.05], [-0.05, 0.03]]), 0, 1)
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, gm.TARGET, moved, scenario.duration, scenario.dt, speed)
    rows = tmp_path / "trajectories.csv"
    _write(rows, oracle, scenario.dt)
    ratios = gm.score(scenario, rows, metric)
    assert ratios["ticks"] == pytest.approx(1.0, rel=1e-6)
    assert ratios["late"] == pytest.approx(1.0, rel=1e-6)


def test_late_is_the_second_half_ratio_not_the_last_instant(tmp_path: Path) -> None:
    # A run that is the oracle until its last 4 s, then stands still: the ratio at the end
    # sees all of it; `late` (each second of the second half) sees it at 4 of 10 seconds.
    scenario = gm.rover_scenario(1, 3, 20.0)
    metric = IndependentMetric()
    starts = np.array([a.start for a in resolve_agents(scenario)])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, gm.TARGET, starts, scenario.duration, scenario.dt, speed)
    spoiled = [p.copy() for p in oracle]
    for p in spoiled:
        p[-40:] = p[-41]
    rows = tmp_path / "trajectories.csv"
    _write(rows, spoiled, scenario.dt)
    ratios = gm.score(scenario, rows, metric)
    assert abs(math.log(ratios["ticks"])) > 0.02
    assert 0.0 < abs(math.log(ratios["late"])) < 0.5 * abs(math.log(ratios["ticks"]))


def test_diagnose_names_the_oracles_dip_and_close_pairs(tmp_path: Path) -> None:
    # The oracle's own paths: both dips are the oracle's, the pairs alike. Then a run whose
    # first two agents drive side by side 1 m apart: close at every tick, the oracle is not.
    scenario = gm.rover_scenario(0, 3, 40.0)
    metric = IndependentMetric()
    starts = np.array([a.start for a in resolve_agents(scenario)])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, gm.TARGET, starts, scenario.duration, scenario.dt, speed)
    rows = tmp_path / "trajectories.csv"
    _write(rows, oracle, scenario.dt)
    why = gm.diagnose(scenario, rows, metric)
    assert why["own_end_dip"] == pytest.approx(why["oracle_end_dip"], rel=1e-6)
    assert why["close_pairs"] == pytest.approx(why["oracle_close_pairs"])
    assert why["oracle_end_dip"] > 0.0
    paired = [oracle[0], np.clip(oracle[0] + [0.04, 0.0], 0.0, 1.0), oracle[2]]
    why = gm.diagnose(scenario, rows, metric, paired)
    assert why["close_pairs"] == 1.0
    assert why["oracle_close_pairs"] < 0.5


def test_the_reachable_yardstick_is_the_oracle_squeezed_off_the_edge_strip(tmp_path: Path) -> None:
    # The tracker's 0.5 m margin on the daemons' 50 m field. A run that is the oracle's own
    # paths scores 1 on the square and, against the oracle kept off the strip, the ratio of
    # the two oracles' E (the strip is what the squeezed one gave up).
    assert gm.reachable_inset() == pytest.approx(0.01)
    scenario = gm.rover_scenario(0, 3, 40.0)
    metric = IndependentMetric()
    starts = np.array([a.start for a in resolve_agents(scenario)])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, gm.TARGET, starts, scenario.duration, scenario.dt, speed)
    inset = gm.squeezed(oracle, gm.reachable_inset())
    assert min(float(p.min()) for p in inset) >= 0.01 - 1e-12
    assert max(float(p.max()) for p in inset) <= 0.99 + 1e-12
    rows = tmp_path / "trajectories.csv"
    _write(rows, oracle, scenario.dt)
    why = gm.diagnose(scenario, rows, metric)
    assert gm.score(scenario, rows, metric)["ticks"] == pytest.approx(1.0, rel=1e-6)
    expected = metric.error(oracle, gm.TARGET) / metric.error(inset, gm.TARGET)
    assert why["ticks_reachable"] == pytest.approx(expected, rel=1e-6)
    assert abs(why["ticks_reachable"] - 1.0) > 1e-3


def test_repeats_move_the_starts_a_hair_and_repeat_zero_is_the_seed() -> None:
    scenario = gm.rover_scenario(2, 3, 120.0)
    assert gm.jittered(scenario, 0, 0.01) is scenario
    base = [a.start for a in resolve_agents(scenario)]
    again = [a.start for a in resolve_agents(gm.jittered(scenario, 1, 0.01))]
    other = [a.start for a in resolve_agents(gm.jittered(scenario, 2, 0.01))]
    moved = [math.dist(a, b) for a, b in zip(base, again, strict=True)]
    assert all(0.0 < d < 0.1 for d in moved)
    assert again != other
    # The same repeat is the same run: a figure can be reproduced.
    assert again == [a.start for a in resolve_agents(gm.jittered(scenario, 1, 0.01))]
    headings = [a.heading for a in resolve_agents(gm.jittered(scenario, 1, 0.01))]
    assert headings == [a.heading for a in resolve_agents(scenario)]


def test_geometric_mean_ci_brackets_the_mean() -> None:
    mean, low, high = gm.geometric_mean_ci([0.5, 2.0, 1.0, 4.0])
    assert mean == pytest.approx(math.exp(np.mean(np.log([0.5, 2.0, 1.0, 4.0]))))
    assert low <= mean <= high


def test_daemon_config_carries_telemetry_rate_and_controller_options(tmp_path: Path) -> None:
    # The daemons of a MAVLink run get the telemetry rate and the controller options the
    # bench asks for, and the core runs with them (`controller_options` used to be left at
    # the controller's defaults whatever the config said).
    scenario = gm.rover_scenario(0, 3, 120.0)
    agent = resolve_agents(scenario)[0]
    stretch = field_scale(scenario, "mavlink")
    tree = daemon_config(
        scenario,
        agent,
        7447,
        [],
        tmp_path,
        "sim",
        "mavlink",
        14550,
        stretch,
        None,
        5.0,
        {"horizon": 16.0},
    )
    config = DaemonConfig.model_validate(tree)
    assert config.vehicle.mavlink is not None
    assert config.vehicle.mavlink.telemetry_hz == 5.0
    settings = CoreSettings.from_config(config)
    assert settings.controller_options == {"horizon": 16.0}
    plain = DaemonConfig.model_validate(
        daemon_config(scenario, agent, 7447, [], tmp_path, "sim", "mavlink", 14550, stretch)
    )
    # The driver's default: a new fix every tick of the default 10 Hz loop.
    assert plain.vehicle.mavlink is not None and plain.vehicle.mavlink.telemetry_hz == 10.0
    assert CoreSettings.from_config(plain).controller_options == {}


# --- the replica ---------------------------------------------------------------------------

FIELD = Workspace(50.0, 50.0)


def _replica(telemetry_hz: float = 5.0, heading: float = 0.0) -> RoverReplica:
    dynamics = Unicycle(speed=FIELD.speed_to_units(2.0), turn_rate=0.8)
    return RoverReplica(
        dynamics,
        FIELD,
        (0.5, 0.5),
        heading,
        model=VehicleModel(),
        sim=SimConfig(wp_speed=3.0),
        telemetry_hz=telemetry_hz,
    )


def _drive(rover: RoverReplica, speed: float, yaw_rate: float, seconds: float) -> None:
    """As the core commands a unicycle: the velocity along the heading it reads, a turn."""
    t = 0.0
    rover.start(0.0)
    while t < seconds - 1e-9:
        heading = rover.read(t).heading
        velocity = (speed * math.cos(heading), speed * math.sin(heading))
        rover.send(VehicleCommand(velocity_en=velocity, yaw_rate=yaw_rate), t)
        t += 0.1
    rover.read(t)


def test_replica_shares_the_motors_on_a_full_rate_turn() -> None:
    # 2 m/s with a full-rate turn: the tracker keeps the arc and the skid-steer body turns at
    # what is left (1.2 m/s, 0.48 rad/s), as over MAVLink; the kinematic in-process vehicle
    # would drive 2 m/s at 0.8 rad/s.
    rover = _replica()
    _drive(rover, 2.0, 0.8, 6.0)
    assert rover.body.speed == pytest.approx(1.2, abs=0.05)
    assert abs(rover.body.rate) == pytest.approx(0.48, abs=0.02)
    # Counter-clockwise in ours is a falling compass heading.
    assert rover.body.rate < 0.0


def test_replica_reports_positions_at_the_telemetry_rate() -> None:
    rover = _replica(telemetry_hz=5.0)
    command = VehicleCommand(velocity_en=(2.0, 0.0), yaw_rate=0.0)
    rover.start(0.0)
    seen, ages = [], []
    for tick in range(40):
        now = tick * 0.1
        state = rover.read(now)
        rover.send(command, now)
        seen.append(state.position_en)
        ages.append(now - state.stamp)
    # A new fix every other tick of a 10 Hz loop, each at most one telemetry period old.
    changes = sum(1 for a, b in itertools.pairwise(seen) if a != b)
    assert 15 <= changes <= 21
    assert max(ages) <= 0.2 + 1e-9 and min(ages) >= 0.0
    fast = _replica(telemetry_hz=10.0)
    fast.start(0.0)
    later = []
    for tick in range(40):
        later.append(fast.read(tick * 0.1).position_en)
        fast.send(command, tick * 0.1)
    assert sum(1 for a, b in itertools.pairwise(later) if a != b) >= 30
    # The truth is logged at every read, where the rover really was.
    assert len(rover.truth) == 40


def test_replica_rejects_a_start_outside_and_a_bad_rate() -> None:
    dynamics = Unicycle(speed=0.04, turn_rate=0.8)
    with pytest.raises(ValueError, match="outside"):
        RoverReplica(dynamics, FIELD, (1.5, 0.5))
    with pytest.raises(ValueError, match="telemetry_hz"):
        RoverReplica(dynamics, FIELD, (0.5, 0.5), telemetry_hz=0.0)


def test_a_starved_daemon_marks_its_run() -> None:
    healthy = {"final_states": {"a1": {"ticks": 1200, "overruns": 30}}}
    starved = {
        "final_states": {"a1": {"ticks": 1200, "overruns": 3}, "a2": {"ticks": 775, "overruns": 41}}
    }
    assert gm.daemon_health(healthy, 1200.0)["starved"] is False
    report = gm.daemon_health(starved, 1200.0)
    assert report["starved"] is True and report["daemon_ticks"] == {"a1": 1200, "a2": 775}
    assert gm.daemon_health({"mode": "in-process"}, 1200.0) == {}


@pytest.mark.parametrize(
    "argv",
    [
        ["--agents", "0"],
        ["--agents", "100000"],
        ["--seeds", "1,x"],
        ["--seeds", "-1"],
        ["--duration", "nan"],
        ["--duration", "1e308"],
        ["--repeats", "0"],
        ["--jitter", "inf"],
        ["--telemetry-hz", "0"],
        ["--option", "horizon=1e308"],
        ["--option", "horizon=16.5"],
        ["--option", "R=nan"],
        ["--option", "unknown=1"],
        ["--option", "horizon"],
    ],
)
def test_a_bad_option_is_a_usage_error_before_any_run(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Refused at parse time, in one line, with argparse's exit code 2: nothing is run.
    with pytest.raises(SystemExit) as exit_info:
        gm.main([*argv, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("python -m tools.bench.ground_mavlink: error:")
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_good_options_are_read_as_the_daemon_reads_them() -> None:
    assert gm.seed_list("0, 1,2") == [0, 1, 2]
    assert gm.controller_options(["horizon=12", "R=0.5"]) == {
        "horizon": 12.0,
        "R": 0.5,
    }
