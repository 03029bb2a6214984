"""Benchmarks for the control laws: `swarmctl bench controller` and `swarmctl bench coverage`.

`controller` times one agent's control step (K = 10, each model's default horizon unless
--horizon) on realistic inputs, the phi_k recompute for a new event, and the c_k + plan
traffic per agent at the defaults, with the machine's load. `coverage` runs our controller
and a decentralized SMC through the in-process simulator at its defaults (the same rates,
memory, delay and loss as the daemons: the same information for both), and a centralized
SMC oracle from the same starts, and scores all three with an independent metric
(`tools.coverage_metric`): the geometric mean over seeds of per-seed ratios, with a
bootstrap CI, since single runs are chaotic.

The metric samples each path once per tick, where both laws decide; between the ticks both
cover less well (E at the midpoints of the ticks is 1.4-8x E at the ticks). Finished runs,
`--daemons` ones included (whose ticks are not the run's), are scored with paths sampled
10 times per tick by `python -m tools.bench.coverage_runs RUN_DIR ...`.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Annotated, Any

import numpy as np
import typer

from agents.basis import CosineBasis, FloatArray
from agents.controller import Controller, ErgodicController, SMCController
from agents.dynamics import Dynamics

app = typer.Typer(help="Benchmarks of the control laws.", no_args_is_help=True)

TARGETS = ("uniform", "bimodal", "ee-dd")
LAWS = ("ergodic", "smc")
REPORT_TIMES = (10.0, 30.0, 60.0)


# -- targets --------------------------------------------------------------------------------


def _gaussian(
    x: FloatArray, y: FloatArray, centre: tuple[float, float], sigma: float
) -> FloatArray:
    return np.asarray(
        np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / (2.0 * sigma * sigma))
    )


def _fallback_density(name: str, basis: CosineBasis, resolution: int = 100) -> FloatArray:
    """Stand-ins for agents.targets' builders (the paper's forms: Sigma = 0.01 I)."""
    gx, gy = basis.grid_axes(resolution)
    x, y = np.meshgrid(gx, gy, indexing="ij")
    if name == "uniform":
        density = np.ones_like(x)
    elif name == "bimodal":
        density = _gaussian(x, y, (0.3, 0.7), 0.1) + _gaussian(x, y, (0.7, 0.3), 0.1)
    elif name == "ee-dd":
        ee = _gaussian(x, y, (0.7, 0.7), 0.1)
        dd = 1.0 - _gaussian(x, y, (0.3, 0.3), 0.1)
        density = ee / ee.mean() + dd / dd.mean()
    else:
        raise ValueError(f"unknown target {name!r}; choose one of {TARGETS}")
    return np.asarray(density / density.mean())


def target_coefficients(name: str, basis: CosineBasis) -> tuple[FloatArray, str]:
    """phi_k of a benchmark target and where it came from (agents.targets or the fallback)."""
    try:
        from agents import targets
    except ImportError:
        return basis.project(_fallback_density(name, basis)), "tools.bench.coverage fallback"
    builders: dict[str, str] = {
        "uniform": "uniform_target",
        "bimodal": "bimodal_target",
        "ee-dd": "ee_dd_target",
    }
    builder = getattr(targets, builders[name], None)
    if builder is None:
        return basis.project(_fallback_density(name, basis)), "tools.bench.coverage fallback"
    return np.asarray(builder().coefficients(basis), dtype=np.float64), "agents.targets"


# -- the swarm simulation -------------------------------------------------------------------


def make_law(
    law: str,
    basis: CosineBasis,
    dynamics: Dynamics,
    dt: float,
    options: dict[str, float] | None = None,
) -> Controller:
    if law == "ergodic":
        return ErgodicController(basis, dynamics, dt, **(options or {}))
    if law == "smc":
        return SMCController(basis, dynamics, dt)
    raise ValueError(f"unknown law {law!r}; choose one of {LAWS}")


def initial_positions(seed: int, agents: int, lengths: tuple[float, float]) -> FloatArray:
    """Seeded uniform positions inside the workspace, the same for every law."""
    rng = np.random.default_rng(seed)
    return rng.uniform((0.0, 0.0), lengths, size=(agents, 2))


def geometric_ratio(
    ratios: Sequence[float], resamples: int = 4000, seed: int = 0
) -> tuple[float, float, float]:
    """Geometric mean of per-seed ratios with a percentile-bootstrap 95% CI (over seeds)."""
    logs = np.log(np.asarray(ratios, dtype=np.float64))
    centre = float(np.exp(logs.mean()))
    if logs.size < 2:
        return centre, math.nan, math.nan
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, logs.size, size=(resamples, logs.size))
    means = logs[picks].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return centre, float(np.exp(low)), float(np.exp(high))


def parse_seeds(text: str) -> list[int]:
    """'0-4' or '0,2,5' or '3' -> a list of seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                first, last = part.split("-", 1)
                seeds.extend(range(int(first), int(last) + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise typer.BadParameter(
                f"--seeds: {part!r} is not a seed or a range like 0-4"
            ) from None
    if not seeds:
        raise typer.BadParameter(f"no seeds in {text!r}")
    return seeds


@dataclass(frozen=True)
class CoverageRun:
    """One run scored by the independent metric (`tools.coverage_metric`)."""

    error: float  # E at the end of the run, pooled from t = 0
    reversals: float  # fraction of agent-ticks whose heading turned by more than 150 degrees
    mean_speed: float  # mean |displacement| / dt over the speed limit
    outside: int  # samples outside the workspace
    seconds: float  # wall-clock seconds of the run


def _path_quality(paths: list[FloatArray], dt: float, speed: float) -> tuple[float, float, int]:
    cos_limit = math.cos(math.radians(150.0))
    reversals = steps = 0
    speeds = []
    outside = 0
    for path in paths:
        outside += int(np.sum((path < -1e-9) | (path > 1.0 + 1e-9)) > 0)
        moves = np.diff(path, axis=0)
        lengths = np.hypot(moves[:, 0], moves[:, 1])
        speeds.append(lengths / (dt * speed))
        a, b, la, lb = moves[:-1], moves[1:], lengths[:-1], lengths[1:]
        live = (la > 1e-12) & (lb > 1e-12)
        dots = np.sum(a * b, axis=1)
        reversals += int(np.sum(live & (dots < cos_limit * la * lb)))
        steps += int(np.sum(live))
    return reversals / max(steps, 1), float(np.mean(np.concatenate(speeds))), outside


CoverageJob = tuple[str, str, int, int, float, dict[str, Any]]


def _coverage_job(job: CoverageJob) -> CoverageRun:
    """One run: `ours` and `smc` through the in-process simulator at its defaults (same
    network, rates and memory as the daemons), `oracle` centralized from the same starts."""
    from tools.bench.coverage_metric import IndependentMetric, oracle_smc
    from tools.sim.inprocess import InProcessSwarm, resolve_agents
    from tools.sim.scenario import load_scenario

    target, law, agents, seed, duration, variant = job
    metric = IndependentMetric()
    scenario = load_scenario(target).with_agents(agents)
    scenario = scenario.model_copy(update={"seed": seed, "duration": duration})
    if "ck_rate" in variant:
        network = scenario.network.model_copy(update={"ck_rate": variant["ck_rate"]})
        scenario = scenario.model_copy(update={"network": network})
    speed = scenario.swarm.dynamics.speed
    started = time.perf_counter()
    if law == "oracle":
        starts = np.array([a.start for a in resolve_agents(scenario)])
        paths = oracle_smc(metric, target, starts, duration, scenario.dt, speed)
    else:
        controller = "ergodic" if law == "ours" else "smc"
        overrides: dict[str, Any] = {}
        if "plan_points" in variant:
            overrides["plan_points"] = variant["plan_points"]
        if law == "ours" and variant.get("options"):
            overrides["controller_options"] = variant["options"]
        swarm = InProcessSwarm(
            scenario.model_copy(update={"controller": controller}), overrides=overrides
        )
        record = swarm.run()
        paths = [rows[:, 1:3] for rows in record.trajectories().values()]
    seconds = time.perf_counter() - started
    reversals, mean_speed, outside = _path_quality(paths, scenario.dt, speed)
    return CoverageRun(metric.error(paths, target), reversals, mean_speed, outside, seconds)


COVERAGE_LAWS = ("ours", "smc", "oracle")


def machine_load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def run_coverage(
    seeds: Sequence[int],
    duration: float,
    agent_counts: Sequence[int] = (6,),
    targets: Sequence[str] = TARGETS,
    processes: int = 2,
    variant: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """`variant`: `ck_rate` (Hz), `plan_points`, `options` (our controller's) to override
    the defaults with; the oracle ignores it."""
    variant = variant or {}
    jobs: list[CoverageJob] = [
        (target, law, n, seed, duration, variant)
        for target in targets
        for n in agent_counts
        for law in COVERAGE_LAWS
        for seed in seeds
    ]
    load_before = machine_load()
    started = time.perf_counter()
    if processes > 1:
        with get_context("spawn").Pool(processes) as pool:
            results = pool.map(_coverage_job, jobs, chunksize=1)
    else:
        results = [_coverage_job(job) for job in jobs]
    elapsed = time.perf_counter() - started
    by_key = {(j[0], j[1], j[2], j[3]): r for j, r in zip(jobs, results, strict=True)}
    rows = []
    all_oracle: list[float] = []
    for target in targets:
        for n in agent_counts:
            runs = {law: [by_key[(target, law, n, s)] for s in seeds] for law in COVERAGE_LAWS}
            ratio_oracle = _ratios(runs["ours"], runs["oracle"])
            ratio_smc = _ratios(runs["ours"], runs["smc"])
            smc_oracle = _ratios(runs["smc"], runs["oracle"])
            if n == agent_counts[0]:
                all_oracle += ratio_oracle
            rows.append(
                {
                    "target": target,
                    "agents": n,
                    "median_error": {
                        law: statistics.median(r.error for r in runs[law]) for law in COVERAGE_LAWS
                    },
                    "ours_over_oracle": _ratio_entry(ratio_oracle),
                    "ours_over_same_information": _ratio_entry(ratio_smc),
                    "same_information_over_oracle": _ratio_entry(smc_oracle),
                    "reversals": {
                        law: statistics.fmean(r.reversals for r in runs[law])
                        for law in COVERAGE_LAWS
                    },
                    "mean_speed": {
                        law: statistics.fmean(r.mean_speed for r in runs[law])
                        for law in COVERAGE_LAWS
                    },
                    "outside": {law: sum(r.outside for r in runs[law]) for law in COVERAGE_LAWS},
                    "run_seconds": {
                        law: statistics.median(r.seconds for r in runs[law])
                        for law in COVERAGE_LAWS
                    },
                }
            )
    from tools.sim.scenario import load_scenario

    network = load_scenario(targets[0]).network
    return {
        "seeds": list(seeds),
        "duration": duration,
        "network": network.model_dump(),
        "memory_s": load_scenario(targets[0]).memory,
        "variant": variant,
        "overall_ours_over_oracle": {
            "agents": agent_counts[0],
            **_ratio_entry(all_oracle),
        },
        "elapsed_s": elapsed,
        "load_before": load_before,
        "load_after": machine_load(),
        "rows": rows,
    }


def _ratios(numerators: Sequence[CoverageRun], denominators: Sequence[CoverageRun]) -> list[float]:
    return [a.error / b.error for a, b in zip(numerators, denominators, strict=True)]


def _ratio_entry(ratios: Sequence[float]) -> dict[str, Any]:
    centre, low, high = geometric_ratio(ratios)
    return {"geomean": centre, "ci95": [low, high], "per_seed": list(ratios)}


def _print_coverage(report: dict[str, Any]) -> None:
    net = report["network"]
    typer.echo(
        f"coverage, independent metric (K=10, GL 200x200), E at {report['duration']:g} s, "
        f"geometric mean over seeds {report['seeds'][0]}-{report['seeds'][-1]} "
        f"[bootstrap 95% CI]"
    )
    typer.echo(
        f"ours and same-information SMC: in-process simulator at its defaults (delay "
        f"{net['delay'] * 1000:g} ms, loss {net['loss'] * 100:g} %, c_k {net['ck_rate']:g} Hz, "
        f"memory {report['memory_s']} s); oracle: centralized SMC, same starts"
    )
    if report["variant"]:
        typer.echo(f"variant: {report['variant']}")

    def fmt(entry: dict[str, Any]) -> str:
        low, high = entry["ci95"]
        return f"{entry['geomean']:6.2f} [{low:5.2f}, {high:5.2f}]"

    typer.echo(
        f"\n  {'target':<8}{'N':>3}  {'ours/oracle':<22}{'ours/same-info':<22}"
        f"{'same-info/oracle':<22}{'rev':>6}{'speed':>7}{'out':>5}"
    )
    for row in report["rows"]:
        typer.echo(
            f"  {row['target']:<8}{row['agents']:>3}  {fmt(row['ours_over_oracle']):<22}"
            f"{fmt(row['ours_over_same_information']):<22}"
            f"{fmt(row['same_information_over_oracle']):<22}"
            f"{row['reversals']['ours']:>6.3f}{row['mean_speed']['ours']:>7.2f}"
            f"{row['outside']['ours']:>5}"
        )
    overall = report["overall_ours_over_oracle"]
    typer.echo(
        f"\n  all targets, N={overall['agents']}: ours/oracle {fmt(overall)}"
        f"\n  median seconds per run (ours / smc / oracle) at N={report['rows'][0]['agents']}: "
        + " / ".join(f"{report['rows'][0]['run_seconds'][law]:.1f}" for law in COVERAGE_LAWS)
        + f"\n  {report['elapsed_s']:.0f} s in all; before: {report['load_before']}; "
        f"after: {report['load_after']}"
    )


@app.command()
def coverage(
    json_output: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds, e.g. 0-9 or 0,3,7.")] = "0-9",
    duration: Annotated[float, typer.Option("--duration", help="Seconds per run.")] = 60.0,
    agents: Annotated[str, typer.Option("--agents", help="Swarm sizes, e.g. 6,12,24.")] = "6",
    target: Annotated[
        list[str] | None, typer.Option("--target", help="A target to run (repeat; default all).")
    ] = None,
    processes: Annotated[int, typer.Option("--processes", help="Worker processes (spawn).")] = 2,
    ck_rate: Annotated[
        float | None, typer.Option("--ck-rate", help="c_k messages per second (default: ours).")
    ] = None,
    plan_points: Annotated[
        int | None, typer.Option("--plan-points", help="Intended-path points sent (0 = none).")
    ] = None,
    option: Annotated[
        list[str] | None,
        typer.Option("--option", help="Our controller's option NAME=VALUE (repeat)."),
    ] = None,
) -> None:
    """E/E_oracle and E/E_same-information of our controller, by an independent metric."""
    if duration <= 0:
        raise typer.BadParameter("duration must be > 0")
    names = target or list(TARGETS)
    for name in names:
        if name not in TARGETS:
            raise typer.BadParameter(f"unknown target {name!r}; choose from {TARGETS}")
    try:
        counts = [int(v) for v in agents.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"--agents: expected sizes like 1,3,6, got {agents!r}") from None
    if not counts or min(counts) < 1:
        raise typer.BadParameter("--agents needs swarm sizes >= 1")
    variant: dict[str, Any] = {}
    if ck_rate is not None:
        if not (ck_rate > 0):
            raise typer.BadParameter("--ck-rate must be > 0")
        variant["ck_rate"] = ck_rate
    if plan_points is not None:
        if plan_points < 0:
            raise typer.BadParameter("--plan-points must be >= 0")
        variant["plan_points"] = plan_points
    options: dict[str, float] = {}
    for item in option or []:
        name, _, value = item.partition("=")
        try:
            options[name.strip()] = float(value)
        except ValueError:
            raise typer.BadParameter(f"--option wants NAME=NUMBER, got {item!r}") from None
    if options:
        variant["options"] = options
    report = run_coverage(parse_seeds(seeds), duration, counts, names, max(1, processes), variant)
    if json_output:
        typer.echo(json.dumps(report, indent=2))
    else:
        _print_coverage(report)


if __name__ == "__main__":
    app()
