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
from pathlib import Path

import numpy as np

from tools.bench.coverage import machine_load
from tools.bench.coverage_metric import IndependentMetric, oracle_smc
from tools.bench.coverage_runs import densify
from tools.sim.inprocess import InProcessSwarm, resolve_agents
from tools.sim.scenario import DynamicsSpec, PlannerSpec, Scenario, SwarmSpec, WorkspaceSpec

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


def score(scenario: Scenario, trajectories: Path, metric: IndependentMetric) -> dict[str, float]:
    """E/E_oracle of the run's rows (`ticks`) and of both paths densified (`dense`)."""
    starts = np.array([a.start for a in resolve_agents(scenario)])
    speed = scenario.swarm.dynamics.speed
    oracle = oracle_smc(metric, TARGET, starts, scenario.duration, scenario.dt, speed)
    paths = _paths(trajectories, scenario.dt)
    return {
        "ticks": metric.error(paths, TARGET) / metric.error(oracle, TARGET),
        "dense": metric.error([densify(p) for p in paths], TARGET)
        / metric.error([densify(p) for p in oracle], TARGET),
    }


def run(seed: int, agents: int, duration: float, vehicle: str, out: Path) -> dict[str, object]:
    """One run (real daemons over Zenoh with `vehicle`, or in-process for `inprocess`)."""
    from tools.logs.outputs import write_outputs

    scenario = rover_scenario(seed, agents, duration)
    folder = out / f"{vehicle}-s{seed}"
    started = time.perf_counter()
    if vehicle == "inprocess":
        record = InProcessSwarm(scenario).run()
        extra: dict[str, object] = {"mode": "in-process"}
    else:
        from tools.sim.launcher import run_with_daemons

        record, extra = run_with_daemons(scenario, folder, vehicle=vehicle)
    write_outputs(record, folder, figures=False, extra=extra)
    ratios = score(scenario, folder / "trajectories.csv", IndependentMetric())
    return {
        "seed": seed,
        "vehicle": vehicle,
        "agents": agents,
        "duration_s": duration,
        **{f"E_over_oracle_{k}": round(v, 3) for k, v in ratios.items()},
        "seconds": round(time.perf_counter() - started, 1),
        "machine": machine_load(),
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench.ground_mavlink")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--agents", type=int, default=3)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--vehicle", choices=("mavlink", "sim", "inprocess"), default="mavlink")
    parser.add_argument("--out", type=Path, default=Path("runs") / "ground-mavlink")
    args = parser.parse_args(argv)
    results = []
    for seed in (int(s) for s in args.seeds.split(",")):
        result = run(seed, args.agents, args.duration, args.vehicle, args.out)
        print(json.dumps(result), flush=True)
        results.append(result)
    for kind in ("ticks", "dense"):
        ratios = [float(r[f"E_over_oracle_{kind}"]) for r in results]  # type: ignore[arg-type]
        geomean = math.exp(sum(math.log(x) for x in ratios) / len(ratios))
        print(f"{args.vehicle}: E/E_oracle {kind} geometric mean {geomean:.2f} (n={len(ratios)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
