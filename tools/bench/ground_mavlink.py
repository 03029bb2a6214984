"""Coverage at rover speeds over real MAVLink: daemons driving `tools.mavsim` rovers, scored
against the centralized oracle at the same speed from the same starts.

    python -m tools.bench.ground_mavlink [--seeds 0,1] [--agents 3] [--duration 120]
        [--vehicle mavlink|sim] [--out DIR]

The built-in benchmark targets are the paper's unit field crossed in a second: at rover
speed that would be a 2 m field at 2 m/s, which no rover can drive, so the launcher gives
them at least a 25 m field at 2 m/s (`tools.sim.launcher.field_scale`), slower than the
scenario's agents in its own units. Here the field is
crossed in `FIELD_M / SPEED_MPS` seconds, as on the real rovers of issue #16 (25 m at
1 m/s, unicycle, 0.8 rad/s, the local planner on); the launcher stretches it to its rover
speed (2 m/s), which keeps the crossings per second. The metric is
`tools.bench.coverage_metric` (the same as `python -m tools.bench.coverage_runs`), on the
daemons' rows as written (`ticks`) and with both paths linear between rows (`dense`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pydantic import ValidationError as PydanticValidationError

from agents.dynamics import Dynamics
from swarmd.config import ControllerOptions
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.workspace import Workspace
from tools.bench.arguments import bounded
from tools.bench.coverage import machine_load
from tools.bench.coverage_metric import IndependentMetric, oracle_smc
from tools.bench.coverage_runs import densify
from tools.mavsim.replica import RoverReplica
from tools.sim.inprocess import InProcessSwarm, ResolvedAgent, VehicleFactory, resolve_agents
from tools.sim.scenario import (
    AgentSpec,
    DynamicsSpec,
    PlannerSpec,
    Scenario,
    SwarmSpec,
    WorkspaceSpec,
)

FIELD_M = 25.0
SPEED_MPS = 1.0
TURN_RATE = 0.8
TARGET = "uniform"


def rover_scenario(seed: int, agents: int, duration: float) -> Scenario:
    """`agents` unicycle rovers crossing the unit field in FIELD_M / SPEED_MPS seconds."""
    return Scenario(
        name="rover-uniform",
        description="uniform coverage at rover speed (25 m at 1 m/s)",
        duration=duration,
        seed=seed,
        workspace=WorkspaceSpec(width=FIELD_M, height=FIELD_M),
        swarm=SwarmSpec(
            count=agents,
            dynamics=DynamicsSpec(model="unicycle", speed=SPEED_MPS / FIELD_M, turn_rate=TURN_RATE),
        ),
        planner=PlannerSpec(enabled=True),
    )


def _paths(trajectories: Path, dt: float) -> list[np.ndarray]:
    """Each agent's rows of trajectories.csv, in tick order: (T, 2) units."""
    rows: dict[str, dict[int, tuple[float, float]]] = {}
    with trajectories.open(encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            tick = round(float(row["t"]) / dt)
            rows.setdefault(row["agent"], {})[tick] = (float(row["x"]), float(row["y"]))
    return [np.array([by[t] for t in sorted(by)]) for _, by in sorted(rows.items())]


def score(
    scenario: Scenario,
    trajectories: Path,
    metric: IndependentMetric,
    paths: list[np.ndarray] | None = None,
) -> dict[str, float]:
    """E/E_oracle of the run's rows (`ticks`) and of both paths densified (`dense`).

    The oracle starts where the run's agents are at t = 0 (their first rows): in-process
    that is the scenario's starts; a MAVLink rover whose daemon was up first has driven a
    little before every daemon was (0-2.7 m in the round-3 runs).
    """
    if paths is None:
        paths = _paths(trajectories, scenario.dt)
    starts = np.array([p[0] for p in paths])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, TARGET, starts, scenario.duration, scenario.dt, speed)
    # E(t) of three rovers over five crossings of the field swings 10x within 15 s, the
    # oracle's too (seed 0: its E at 105 s and 120 s are 0.0053 and 0.0014), so the ratio
    # at the end is mostly where in a sweep each run ended. `late` is the geometric mean of
    # E(t)/E_oracle(t) over the second half (each second): the same comparison, repeatable
    # enough to tell changes apart (notes/h-mavcov-round4.md).
    ticks = round(1.0 / scenario.dt)
    steps = range(len(oracle[0]) // 2 + ticks, len(oracle[0]) + 1, ticks)
    late = [
        math.log(
            metric.error([p[:n] for p in paths], TARGET)
            / metric.error([o[:n] for o in oracle], TARGET)
        )
        for n in steps
    ]
    return {
        "late": math.exp(sum(late) / len(late)),
        "ticks": metric.error(paths, TARGET) / metric.error(oracle, TARGET),
        "dense": metric.error([densify(p) for p in paths], TARGET)
        / metric.error([densify(p) for p in oracle], TARGET),
    }


CLOSE_PAIR_UNITS = 0.1
"""Two rovers this close (units: 2.5 m on the 25 m field) cover much the same ground."""


def reachable_inset() -> float:
    """The strip along each edge (units) that the rovers cannot reach: the tracker stops
    them `edge_margin_m` short of an edge (`swarmd.vehicle.tracker`), on the daemons' field
    (`field_scale`: 50 m), so 0.01 units."""
    from swarmd.vehicle.model import VehicleModel
    from tools.sim.launcher import field_scale

    scenario = rover_scenario(0, 1, 1.0)
    field_m = FIELD_M * field_scale(scenario, "mavlink")
    return VehicleModel().edge_margin_m / field_m


def squeezed(paths: list[np.ndarray], inset: float) -> list[np.ndarray]:
    """Paths (T, 2) on the unit square mapped affinely onto [inset, 1 - inset]^2."""
    return [inset + (1.0 - 2.0 * inset) * p for p in paths]


def diagnose(
    scenario: Scenario,
    trajectories: Path,
    metric: IndependentMetric,
    paths: list[np.ndarray] | None = None,
) -> dict[str, float]:
    """What a run's end-point ratio is made of (printed beside `score`, never part of it).

    - `oracle_end_dip`, `own_end_dip`: E at the end over the geometric mean of E(t) over the
      second half (each second), for the oracle and for the run. Far below 1: the run ended
      at the bottom of a sweep. Seed 0's oracle ends at 0.17 of its own second-half level
      (E 0.0014 at 120 s), so any law that is level with it over the second half scores
      about 5x there: the end-point ratio is mostly the oracle's dip.
    - `close_pairs`, `oracle_close_pairs`: the share of ticks at which some pair of agents is
      within `CLOSE_PAIR_UNITS` (two rovers covering the same ground).
    - `ticks_reachable`: E over the E of the oracle's own paths squeezed onto the field the
      rovers can reach (`reachable_inset`, `squeezed`): what the score would be if the
      oracle paid the edge strip too. A yardstick for the edge floor only, never the target's
      figure (that stays `score`'s `ticks`, against the oracle on the whole square).
    """
    if paths is None:
        paths = _paths(trajectories, scenario.dt)
    length = min(len(p) for p in paths)
    paths = [p[:length] for p in paths]
    starts = np.array([p[0] for p in paths])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, TARGET, starts, scenario.duration, scenario.dt, speed)
    ticks = round(1.0 / scenario.dt)

    def end_dip(run: list[np.ndarray]) -> float:
        total = min(len(p) for p in run)
        steps = range(total // 2 + ticks, total + 1, ticks)
        logs = [math.log(metric.error([p[:n] for p in run], TARGET)) for n in steps]
        return math.exp(logs[-1] - sum(logs) / len(logs))

    def close(run: list[np.ndarray]) -> float:
        total = min(len(p) for p in run)
        gaps = [
            np.linalg.norm(a[:total] - b[:total], axis=1)
            for i, a in enumerate(run)
            for b in run[i + 1 :]
        ]
        if not gaps:
            return 0.0
        return float(np.mean(np.min(gaps, axis=0) < CLOSE_PAIR_UNITS))

    return {
        "ticks_reachable": metric.error(paths, TARGET)
        / metric.error(squeezed(oracle, reachable_inset()), TARGET),
        "oracle_end_dip": end_dip(oracle),
        "own_end_dip": end_dip(paths),
        "close_pairs": close(paths),
        "oracle_close_pairs": close(oracle),
    }


def jittered(scenario: Scenario, repeat: int, jitter: float) -> Scenario:
    """`scenario` with every start moved by N(0, jitter^2) units per axis (repeat 0: as it
    is), the headings kept: the same seed, run again from a hair away."""
    if repeat == 0 or jitter == 0.0:
        return scenario
    rng = np.random.default_rng([scenario.seed, repeat])
    lengths = Workspace(scenario.workspace.width, scenario.workspace.height).lengths
    specs = []
    for agent in resolve_agents(scenario):
        moved = [
            min(max(c + jitter * float(rng.standard_normal()), 0.01 * size), 0.99 * size)
            for c, size in zip(agent.start, lengths, strict=True)
        ]
        specs.append(AgentSpec(id=agent.id, start=(moved[0], moved[1]), heading=agent.heading))
    swarm = scenario.swarm.model_copy(update={"count": 0})
    return scenario.model_copy(update={"swarm": swarm, "agents": tuple(specs)})


def replica_scenario(scenario: Scenario) -> Scenario:
    """The scenario on the daemons' field (`field_scale`: 50 m at 2 m/s), the same units:
    the planner's metres (separation, body, braking) are then the MAVLink run's."""
    from tools.sim.launcher import field_scale

    stretch = field_scale(scenario, "mavlink")
    ws = scenario.workspace
    field = WorkspaceSpec(width=ws.width * stretch, height=ws.height * stretch)
    return scenario.model_copy(update={"workspace": field})


def _replica_factory(
    scenario: Scenario, telemetry_hz: float, built: list[RoverReplica]
) -> VehicleFactory:
    from swarmd.vehicle.model import VehicleModel
    from tools.mavsim.config import SimConfig
    from tools.sim.launcher import ROVER_SPEED_MPS

    def build(agent: ResolvedAgent, dynamics: Dynamics, workspace: Workspace) -> RoverReplica:
        rover = RoverReplica(
            dynamics,
            workspace,
            agent.start,
            agent.heading,
            model=VehicleModel(),
            sim=SimConfig(wp_speed=ROVER_SPEED_MPS + 1.0),
            telemetry_hz=telemetry_hz,
        )
        built.append(rover)
        return rover

    return build


def run(
    seed: int,
    agents: int,
    duration: float,
    vehicle: str,
    out: Path,
    repeat: int = 0,
    jitter: float = 0.0,
    telemetry_hz: float | None = None,
    options: dict[str, float] | None = None,
    skid_steer: bool | None = None,
) -> dict[str, object]:
    """One run: real daemons over Zenoh with `vehicle` (`mavlink`, `sim`), in-process with
    the kinematic vehicle (`inprocess`) or with the MAVLink rover's replica (`replica`).
    In-process repeats start `jitter` units away (`jittered`); daemon repeats just run again.
    `telemetry_hz`: the MAVLink driver's (and the replica's) LOCAL_POSITION_NED rate;
    `options`: the controller's options (`controller_options`, e.g. horizon); `skid_steer`:
    in-process, whether the local planner plans with skid-steer mixing (None: as the
    daemons' `CoreSettings.from_config` would)."""
    from tools.logs.outputs import write_outputs

    scenario = rover_scenario(seed, agents, duration)
    folder = out / (f"{vehicle}-s{seed}" + (f"-r{repeat}" if repeat else ""))
    started = time.perf_counter()
    rovers: list[RoverReplica] = []
    overrides: dict[str, object] = {"controller_options": dict(options)} if options else {}
    if skid_steer is not None:
        overrides["skid_steer"] = skid_steer
    truth: list[np.ndarray] | None = None
    if vehicle in ("inprocess", "replica"):
        scenario = jittered(scenario, repeat, jitter)
        if vehicle == "replica":
            scenario = replica_scenario(scenario)
            hz = telemetry_hz if telemetry_hz is not None else MavlinkConfig().telemetry_hz
            factory = _replica_factory(scenario, hz, rovers)
            record = InProcessSwarm(
                scenario, overrides=overrides or None, vehicle_factory=factory
            ).run()
            truth = [np.array([(x, y) for _, x, y in r.truth]) for r in rovers]
        else:
            record = InProcessSwarm(scenario, overrides=overrides or None).run()
        extra: dict[str, object] = {"mode": "in-process", "vehicle": vehicle}
    else:
        from tools.sim.launcher import run_with_daemons

        record, extra = run_with_daemons(
            scenario,
            folder,
            vehicle=vehicle,
            telemetry_hz=telemetry_hz,
            controller_options=options,
        )
    write_outputs(record, folder, figures=False, extra=extra)
    # The replica is scored where its rovers were (as the daemons' states are), not where
    # their cores last had a fix.
    metric = IndependentMetric()
    ratios = score(scenario, folder / "trajectories.csv", metric, truth)
    why = diagnose(scenario, folder / "trajectories.csv", metric, truth)
    return {
        "seed": seed,
        "repeat": repeat,
        "vehicle": vehicle,
        "telemetry_hz": telemetry_hz,
        "options": options or {},
        "agents": agents,
        "duration_s": duration,
        **{f"E_over_oracle_{k}": round(v, 3) for k, v in ratios.items()},
        **{k: round(v, 3) for k, v in why.items()},
        **daemon_health(extra, duration / scenario.dt),
        "seconds": round(time.perf_counter() - started, 1),
        "machine": machine_load(),
    }


STARVED_TICKS = 0.95
"""A daemon that ran fewer than this share of the run's ticks was starved of CPU: its run
measures the machine (at a load of 38-45 on 2 cores, seed 2 ran 723-775 of 1200 ticks,
with 2 s link losses and GUIDED timeouts, and scored 4.5x), not the vehicle model."""


def daemon_health(extra: Mapping[str, object], ticks: float) -> dict[str, object]:
    """Each daemon's ticks and overruns, and whether any was starved (daemon runs only)."""
    states = extra.get("final_states")
    if not isinstance(states, dict) or not states:
        return {}
    ran = {a: (int(s["ticks"]), int(s["overruns"])) for a, s in sorted(states.items())}
    return {
        "daemon_ticks": {a: t for a, (t, _) in ran.items()},
        "daemon_overruns": {a: o for a, (_, o) in ran.items()},
        "starved": min(t for t, _ in ran.values()) < STARVED_TICKS * ticks,
    }


def geometric_mean_ci(ratios: list[float], draws: int = 2000) -> tuple[float, float, float]:
    """(geometric mean, 2.5 %, 97.5 %) of a bootstrap over the runs."""
    logs = np.log(np.asarray(ratios, dtype=np.float64))
    boot = np.random.default_rng(0).choice(logs, (draws, len(logs))).mean(axis=1)
    low, high = np.percentile(boot, [2.5, 97.5])
    return math.exp(float(logs.mean())), math.exp(float(low)), math.exp(float(high))


def seed_list(text: str) -> list[int]:
    """`--seeds`: comma-separated seeds, each in [0, 2**31), at most 1000 of them."""
    read = bounded(int, 0, 2**31 - 1)
    seeds = [int(read(item.strip())) for item in text.split(",")]
    if len(seeds) > 1000:
        raise argparse.ArgumentTypeError(f"{len(seeds)} seeds: at most 1000")
    return seeds


def controller_options(items: list[str]) -> dict[str, float]:
    """`--option KEY=VALUE` items, checked as the daemon's `controller_options` table is.

    Raises:
        ValueError: naming the item that is not KEY=NUMBER, or the key that is unknown or
            out of its bound.
    """
    options: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--option wants KEY=NUMBER, got {item!r}")
        try:
            options[key.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--option wants KEY=NUMBER, got {item!r}") from None
    try:
        ControllerOptions.model_validate(options)
    except PydanticValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise ValueError(f"--option {where}: {first['msg']}") from None
    return options


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.ground_mavlink")
    parser.add_argument("--seeds", type=seed_list, default=[0])
    parser.add_argument("--agents", type=bounded(int, 1, 32), default=3)
    parser.add_argument("--duration", type=bounded(float, 1.0, 3600.0), default=120.0)
    parser.add_argument(
        "--vehicle", choices=("mavlink", "sim", "inprocess", "replica"), default="mavlink"
    )
    parser.add_argument("--repeats", type=bounded(int, 1, 100), default=1, help="runs per seed")
    parser.add_argument(
        "--jitter",
        type=bounded(float, 0.0, 0.25),
        default=0.01,
        help="in-process repeats: starts moved by this (units, std per axis; 0.01 = 0.5 m "
        "on the daemons' 50 m field)",
    )
    parser.add_argument("--telemetry-hz", type=bounded(float, 0.5, 50.0), default=None)
    parser.add_argument(
        "--skid-steer",
        choices=("on", "off"),
        default=None,
        help="in-process: the local planner's skid-steer mixing (default: the daemons')",
    )
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a controller option (e.g. horizon=16); again for more",
    )
    parser.add_argument("--out", type=Path, default=Path("runs") / "ground-mavlink")
    args = parser.parse_args(argv)
    try:
        options = controller_options(args.option)
    except ValueError as error:
        parser.error(str(error))
    results = []
    for seed in args.seeds:
        for repeat in range(args.repeats):
            result = run(
                seed,
                args.agents,
                args.duration,
                args.vehicle,
                args.out,
                repeat,
                args.jitter,
                args.telemetry_hz,
                options,
                None if args.skid_steer is None else args.skid_steer == "on",
            )
            print(json.dumps(result), flush=True)
            results.append(result)
    for kind in ("ticks", "dense", "late"):
        ratios = [float(r[f"E_over_oracle_{kind}"]) for r in results]  # type: ignore[arg-type]
        mean, low, high = geometric_mean_ci(ratios)
        print(
            f"{args.vehicle}: E/E_oracle {kind} geometric mean {mean:.2f} "
            f"[95% CI {low:.2f}, {high:.2f}] (n={len(ratios)}; {machine_load()})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
