"""`swarmctl bench ground`: obstacles, separation and edges on the ground, and a DD's avoidance.

Part 1 (issue #16's target): N = 12 unicycle rovers (1.5 m/s, 0.8 rad/s, as the rover's
`[vehicle.model]`) in a 20 m x 20 m field with two no-go zones, 10 seeds, 300 s, through the
in-process simulator (the daemons' own cores, their local planners, states and c_k over the
simulated network). Counted over every 10 Hz sample: obstacle entries (a centre inside a
zone; and a body, `robot_radius_m`, overlapping one), pairs closer than `min_separation_m`,
samples outside the field (centre; and body over the edge), robots stationary for more than
5 s (every robot is commanded all the time in the simulator). All must be 0. The swarm's
ergodic metric of the whole run on the free space (the uniform target on the field less the
zones), against the same seeds without zones (there the free space is the whole field).

The target with zones: the uniform density on the free space, set as each core's phi_k
before the run (what the books compose once the zones are part of the target).

Part 2: a DD's avoidance at 1 m/s in a 25 m field (3 rovers, as on the real rovers): the
swarm's share of time within 3.75 m of the DD in a sliding 10 s window, from the DD's
arrival, against the share over the 60 s before it; how long until it halves. The rovers
run their local planners, as the robots do, with the DD's keep-out (`--dd-keep-out`
standard deviations, `CoreSettings.dd_keep_out_sigmas`; 0: only the target repels).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from agents.basis import CosineBasis, FloatArray, ergodic_metric
from agents.local_planner import polygon_signed_distance
from swarmd.local_planning import PlanCall
from tools.bench.coverage import machine_load
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import AgentSpec, DynamicsSpec, Scenario, Step, SwarmSpec, WorkspaceSpec

FIELD_M = 20.0
SPEED_MPS = 1.5
TURN_RATE = 0.8
MIN_SEPARATION_M = 1.0
ROBOT_RADIUS_M = 0.3
STATIONARY_S = 5.0
STATIONARY_M = 0.25
# Two obstacles (metres in the 20 m field): a 3 m x 3 m block and a 4 m x 2 m slab.
ZONES_M: tuple[tuple[tuple[float, float], ...], ...] = (
    ((5.0, 11.0), (8.0, 11.0), (8.0, 14.0), (5.0, 14.0)),
    ((12.0, 5.0), (16.0, 5.0), (16.0, 7.0), (12.0, 7.0)),
)
DD_FIELD_M = 25.0
DD_RADIUS_M = 3.75
DD_WINDOW_S = 10.0


@dataclass(frozen=True)
class GroundResult:
    seed: int
    zones: bool
    zone_entries: int
    body_zone_entries: int
    close_pairs: int
    min_distance_m: float
    outside: int
    body_outside: int
    stationary: int
    metric_free: float
    interventions: int
    seconds: float


def _starts(seed: int, count: int, field_m: float, zones: Sequence[FloatArray]) -> list[Any]:
    """Seeded starts (metres) >= 2 separations apart, 1.5 m from the edges and the zones."""
    rng = np.random.default_rng(10_000 + seed)
    chosen: list[FloatArray] = []
    while len(chosen) < count:
        p = rng.uniform(1.5, field_m - 1.5, 2)
        if any(np.linalg.norm(p - q) < 2.0 * MIN_SEPARATION_M for q in chosen):
            continue
        if any(polygon_signed_distance(p[None], z)[0] < 1.5 for z in zones):
            continue
        chosen.append(p)
    return chosen


def _free_target(basis: CosineBasis, zones: Sequence[FloatArray], resolution: int = 200) -> Any:
    gx, gy = basis.grid_axes(resolution)
    x, y = np.meshgrid(gx, gy, indexing="ij")
    points = np.stack([x.ravel(), y.ravel()], axis=1)
    free = np.ones(points.shape[0])
    for zone in zones:
        free[polygon_signed_distance(points, zone) < 0.0] = 0.0
    density = free.reshape(x.shape)
    return basis.project(density / density.mean()), free.reshape(x.shape)


def unicycle_scenario(
    name: str,
    seed: int,
    duration: float,
    field_m: float,
    speed: float,
    starts_m: Sequence[FloatArray],
    headings: Sequence[float],
) -> Scenario:
    """A square field of `field_m` metres with unicycles (`speed` m/s, `TURN_RATE`) at
    `starts_m` (metres, (2,) each) facing `headings` (rad), in workspace units (the field's
    side is 1).

    Raises ValueError if `starts_m` and `headings` differ in length.
    """
    if len(starts_m) != len(headings):
        raise ValueError(f"{len(starts_m)} starts but {len(headings)} headings")
    scale = 1.0 / field_m
    agents = tuple(
        AgentSpec(
            id=f"r{i + 1:02d}",
            start=(float(p[0] * scale), float(p[1] * scale)),
            heading=float(heading),
        )
        for i, (p, heading) in enumerate(zip(starts_m, headings, strict=True))
    )
    return Scenario(
        name=name,
        duration=duration,
        seed=seed,
        workspace=WorkspaceSpec(width=field_m, height=field_m),
        swarm=SwarmSpec(
            count=0,
            dynamics=DynamicsSpec(model="unicycle", speed=speed * scale, turn_rate=TURN_RATE),
        ),
        agents=agents,
    )


def _scenario(seed: int, count: int, duration: float, field_m: float, speed: float) -> Scenario:
    zones = [np.array(z) for z in ZONES_M]
    starts = _starts(seed, count, field_m, zones)
    headings = [
        float(np.random.default_rng(seed * 97 + i).uniform(-math.pi, math.pi))
        for i in range(len(starts))
    ]
    return unicycle_scenario("ground", seed, duration, field_m, speed, starts, headings)


def _stationary_episodes(track: FloatArray, dt: float) -> int:
    """Runs of samples from which the robot stays within STATIONARY_M for STATIONARY_S."""
    window = round(STATIONARY_S / dt)
    if len(track) <= window:
        return 0
    views = np.lib.stride_tricks.sliding_window_view(track, (window + 1, 2))[:, 0]
    spread = np.max(np.linalg.norm(views - views[:, :1, :], axis=-1), axis=1)
    still = spread < STATIONARY_M
    return int(np.count_nonzero(still[1:] & ~still[:-1]) + int(still[0]))


def _ground_swarm(
    seed: int, with_zones: bool, count: int, duration: float, speed: float
) -> tuple[InProcessSwarm, Scenario, Any]:
    """The swarm of one seeded obstacle run (the target set on every core), its scenario
    and the target's coefficients on the free space."""
    field_m = FIELD_M
    scale = 1.0 / field_m
    zones_units = tuple(tuple((x * scale, y * scale) for x, y in z) for z in ZONES_M)
    scenario = _scenario(seed, count, duration, field_m, speed)
    overrides: dict[str, Any] = {
        "local_planner": True,
        "min_separation_m": MIN_SEPARATION_M,
        "robot_radius_m": ROBOT_RADIUS_M,
        "no_go_zones": zones_units if with_zones else (),
    }
    swarm = InProcessSwarm(scenario, overrides=overrides)
    zone_arrays = [np.array(z) for z in zones_units]
    first = next(iter(swarm.cores.values()))
    phik, _ = _free_target(first.basis, zone_arrays if with_zones else [])
    for core in swarm.cores.values():
        core.recompose()
        core.phik = phik.copy()
    return swarm, scenario, phik


def ground_run(job: tuple[int, bool, int, float, float]) -> GroundResult:
    """One seeded run, with or without the zones; counts in metres."""
    seed, with_zones, count, duration, speed = job
    started = time.perf_counter()
    field_m = FIELD_M
    scale = 1.0 / field_m
    swarm, scenario, phik = _ground_swarm(seed, with_zones, count, duration, speed)
    first = next(iter(swarm.cores.values()))
    record = swarm.run()
    tracks = {a: t[:, 1:3] / scale for a, t in record.trajectories().items()}
    zones_m = [np.array(z) for z in ZONES_M]
    entries = body = outside = body_out = stationary = 0
    for track in tracks.values():
        if with_zones:
            for zone in zones_m:
                signed = polygon_signed_distance(track, zone)
                entries += int(np.count_nonzero(signed < 0.0))
                body += int(np.count_nonzero(signed < ROBOT_RADIUS_M))
        edge = np.minimum(
            np.minimum(track[:, 0], field_m - track[:, 0]),
            np.minimum(track[:, 1], field_m - track[:, 1]),
        )
        outside += int(np.count_nonzero(edge < 0.0))
        body_out += int(np.count_nonzero(edge < ROBOT_RADIUS_M))
        stationary += _stationary_episodes(track, scenario.dt)
    stacked = np.stack([tracks[a] for a in sorted(tracks)])  # (N, T, 2)
    gaps = np.linalg.norm(stacked[:, None] - stacked[None, :], axis=-1)
    upper = np.triu_indices(len(tracks), 1)
    pair_gaps = gaps[upper[0], upper[1]]
    close = int(np.count_nonzero(pair_gaps < MIN_SEPARATION_M))
    positions = stacked.reshape(-1, 2) * scale
    ck = np.mean(first.basis.values(positions), axis=0)
    return GroundResult(
        seed=seed,
        zones=with_zones,
        zone_entries=entries,
        body_zone_entries=body,
        close_pairs=close,
        min_distance_m=float(np.min(pair_gaps)) if pair_gaps.size else math.inf,
        outside=outside,
        body_outside=body_out,
        stationary=stationary,
        metric_free=float(ergodic_metric(first.basis, ck, phik)),
        interventions=sum(c.planning.interventions for c in swarm.cores.values()),
        seconds=time.perf_counter() - started,
    )


# -- explaining one run: each stationary episode and close pair, with the planner's calls --


def _still_starts(track: FloatArray, dt: float) -> list[int]:
    """Sample indices where a stationary episode (as `_stationary_episodes` counts) starts."""
    window = round(STATIONARY_S / dt)
    if len(track) <= window:
        return []
    views = np.lib.stride_tricks.sliding_window_view(track, (window + 1, 2))[:, 0]
    spread = np.max(np.linalg.norm(views - views[:, :1, :], axis=-1), axis=1)
    still = spread < STATIONARY_M
    return [int(k) for k in np.nonzero(still & ~np.concatenate([[False], still[:-1]]))[0]]


def _call_line(call: PlanCall, scale: float) -> str:
    s, u, chosen = call.state, call.desired, call.plan
    return (
        f"({s[0] / scale:5.2f},{s[1] / scale:5.2f}) heading {s[2]:+.2f} stalled "
        f"{call.stalled:3.1f} s wants ({u[0] / scale:.2f} m/s,{u[1]:+.2f}) drives "
        f"({chosen.control[0] / scale:.2f} m/s,{chosen.control[1]:+.2f}) penetration "
        f"{chosen.penetration / scale:.3f} m yields to {','.join(chosen.yielded) or '-'}"
    )


def explain_run(job: tuple[int, bool, int, float, float]) -> list[str]:
    """One seeded run, told: each stationary episode (where, the walls, the robots within
    3 m, the planner's calls every 0.5 s from 2 s before it) and each pair closer than
    `min_separation_m` (both robots' calls every 0.2 s from 3 s before)."""
    seed, with_zones, count, duration, speed = job
    scale = 1.0 / FIELD_M
    swarm, scenario, _ = _ground_swarm(seed, with_zones, count, duration, speed)
    for core in swarm.cores.values():
        core.planning.trace = []
    record = swarm.run()
    tracks = {a: t[:, 1:3] / scale for a, t in sorted(record.trajectories().items())}
    agents = list(tracks)
    times = next(iter(record.trajectories().values()))[:, 0]
    stacked = np.stack([tracks[a] for a in agents])  # (N, T, 2) m
    traces = {a: swarm.cores[a].planning.trace or [] for a in agents}
    stamps = {a: np.array([c.now for c in traces[a]]) for a in agents}

    def call(agent: str, k: int) -> str:
        index = min(int(np.searchsorted(stamps[agent], times[k] - 1e-6)), len(traces[agent]) - 1)
        return _call_line(traces[agent][index], scale) if index >= 0 else "no call"

    def near(i: int, k: int, within: float) -> str:
        gaps = np.linalg.norm(stacked[:, k] - stacked[i, k], axis=1)
        return " ".join(
            f"{agents[j]}@{gaps[j]:.2f}" for j in np.argsort(gaps) if j != i and gaps[j] < within
        )

    lines = [f"seed {seed} {'with' if with_zones else 'without'} zones, {duration:g} s"]
    last = len(times) - 1
    for i, agent in enumerate(agents):
        for k in _still_starts(stacked[i], scenario.dt):
            x, y = stacked[i, k]
            lines.append(
                f"  stationary {agent} from {times[k]:.1f} s at ({x:.2f},{y:.2f}) m, walls "
                f"W {x:.2f} E {FIELD_M - x:.2f} S {y:.2f} N {FIELD_M - y:.2f}, near "
                f"{near(i, k, 3.0) or '-'}"
            )
            window = round(STATIONARY_S / scenario.dt)
            for kk in range(max(0, k - 20), min(last, k + window + 10) + 1, 5):
                lines.append(f"    {times[kk]:6.1f} {call(agent, kk)}; near {near(i, kk, 2.5)}")
    for i in range(len(agents)):
        for j in range(i + 1, len(agents)):
            gaps = np.linalg.norm(stacked[i] - stacked[j], axis=1)
            close = gaps < MIN_SEPARATION_M
            if not close.any():
                continue
            k, first = int(np.argmin(gaps)), int(np.argmax(close))
            lines.append(
                f"  close {agents[i]}-{agents[j]}: {gaps[k]:.3f} m at {times[k]:.1f} s, "
                f"{int(close.sum())} samples below {MIN_SEPARATION_M} m from {times[first]:.1f} s"
            )
            for kk in range(max(0, first - 30), min(last, k + 4) + 1, 2):
                for a in (agents[i], agents[j]):
                    lines.append(f"    {times[kk]:6.1f} {a} {call(a, kk)}; gap {gaps[kk]:.3f}")
    return lines


# -- DD avoidance timing ------------------------------------------------------------------


def dd_run(
    job: tuple[int, int, float, float, float, float, float, float],
) -> tuple[FloatArray, float]:
    """One seeded DD run: the share of samples within DD_RADIUS_M of the DD in each sliding
    window after its arrival (one value per tick), and the share over the `before` s before.

    job: (seed, agents, before (s), after (s), speed (m/s), sigma (units), weight, keep-out
    (standard deviations)).
    """
    seed, count, before, after, speed, sigma, weight, keep_out = job
    field_m = DD_FIELD_M
    scale = 1.0 / field_m
    dd = (0.5, 0.5)
    scenario = Scenario(
        name="dd-timing",
        duration=before + after,
        seed=seed,
        workspace=WorkspaceSpec(width=field_m, height=field_m),
        swarm=SwarmSpec(
            count=count,
            dynamics=DynamicsSpec(model="unicycle", speed=speed * scale, turn_rate=TURN_RATE),
        ),
        timeline=(
            Step(
                at=before,
                do="event",
                id="dd1",
                kind="dd",
                position=dd,
                sigma=(sigma, sigma),
                weight=weight,
            ),
        ),
    )
    overrides: dict[str, Any] = {
        "local_planner": True,
        "min_separation_m": MIN_SEPARATION_M,
        "robot_radius_m": ROBOT_RADIUS_M,
        "dd_keep_out_sigmas": keep_out,
    }
    record = InProcessSwarm(scenario, overrides=overrides).run()
    tracks = np.stack([t[:, 1:3] for t in record.trajectories().values()])  # (N, T, 2)
    near = np.linalg.norm(tracks - np.array(dd), axis=-1) < DD_RADIUS_M * scale  # (N, T)
    per_tick = near.mean(axis=0)
    split = round(before / scenario.dt)
    window = round(DD_WINDOW_S / scenario.dt)
    after_ticks = per_tick[split:]
    sliding = np.convolve(after_ticks, np.ones(window) / window, mode="full")[: len(after_ticks)]
    counts = np.minimum(np.arange(1, len(after_ticks) + 1), window)
    sliding = sliding * window / counts
    return sliding, float(per_tick[:split].mean())


def halving_time(sliding: FloatArray, baseline: float, dt: float) -> float:
    """Seconds from the DD's arrival until the sliding share is at most half the baseline
    (the window's end), for the first full window; inf if never."""
    window = round(DD_WINDOW_S / dt)
    below = np.nonzero(sliding[window - 1 :] <= 0.5 * baseline)[0]
    return float((below[0] + window) * dt) if below.size else math.inf


# -- the command ----------------------------------------------------------------------------


def _pool_map(
    function: Any, jobs: list[Any], processes: int, progress: Path | None = None
) -> list[Any]:
    """Every job's result, in order; with `progress`, each `GroundResult` is also appended
    to that file as one JSON line (with the machine's load) as soon as it is done, so a long
    run that is cut short leaves what it measured."""

    def note(result: Any) -> None:
        if progress is not None and isinstance(result, GroundResult):
            with progress.open("a") as out:
                out.write(json.dumps({**asdict(result), "machine": machine_load()}) + "\n")

    if processes <= 1 or len(jobs) <= 1:
        results = []
        for job in jobs:
            results.append(function(job))
            note(results[-1])
        return results
    with get_context("spawn").Pool(processes) as pool:
        results = []
        for result in pool.imap(function, jobs, chunksize=1):
            note(result)
            results.append(result)
        return results


def ground(
    quick: Annotated[bool, typer.Option(help="3 seeds x 60 s, and 4 DD seeds.")] = False,
    seeds: Annotated[int, typer.Option(min=1, help="Seeds of the obstacle runs.")] = 10,
    duration: Annotated[float, typer.Option(min=1.0, help="Seconds per obstacle run.")] = 300.0,
    agents: Annotated[int, typer.Option(min=1, help="Rovers in the obstacle runs.")] = 12,
    speed: Annotated[float, typer.Option(min=0.1, help="Top speed (m/s).")] = SPEED_MPS,
    dd_seeds: Annotated[int, typer.Option(min=0, help="Seeds of the DD timing (0: skip).")] = 10,
    dd_agents: Annotated[int, typer.Option(min=1, help="Rovers in the DD timing.")] = 3,
    dd_sigma: Annotated[float, typer.Option(min=1e-4, help="DD sigma (units).")] = 0.01,
    dd_weight: Annotated[float, typer.Option(min=1e-3, help="DD weight.")] = 1.0,
    dd_keep_out: Annotated[
        float, typer.Option(min=0.0, help="The planners' DD keep-out, standard deviations.")
    ] = 1.5,
    processes: Annotated[int, typer.Option(min=1, help="Worker processes.")] = 2,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON only.")] = False,
    progress: Annotated[
        Path | None, typer.Option(help="Append each obstacle run's counts here (JSON lines).")
    ] = None,
    explain: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Only this seed, with and without the zones: print each stationary episode "
            "and close pair with positions, neighbours and the planner's calls.",
        ),
    ] = None,
) -> None:
    """Obstacles, separation, edges and stalls of N rovers on the ground, and DD timing."""
    if explain is not None:
        jobs = [(explain, z, agents, duration, speed) for z in (True, False)]
        for lines in _pool_map(explain_run, jobs, processes):
            typer.echo("\n".join(lines))
        return
    if quick:
        seeds, duration, dd_seeds = min(seeds, 3), min(duration, 60.0), min(dd_seeds, 4)
    started = time.perf_counter()
    # Seed by seed, with then without the zones: a run cut short leaves whole pairs.
    jobs = [(s, z, agents, duration, speed) for s in range(seeds) for z in (True, False)]
    results: list[GroundResult] = _pool_map(ground_run, jobs, processes, progress)
    with_zones = [r for r in results if r.zones]
    without = [r for r in results if not r.zones]
    counts = {
        name: sum(getattr(r, name) for r in with_zones)
        for name in (
            "zone_entries",
            "body_zone_entries",
            "close_pairs",
            "outside",
            "body_outside",
            "stationary",
        )
    }
    counts["close_pairs_without_zones"] = sum(r.close_pairs for r in without)
    counts["stationary_without_zones"] = sum(r.stationary for r in without)
    ratios = [a.metric_free / b.metric_free for a, b in zip(with_zones, without, strict=True)]
    summary: dict[str, Any] = {
        "setup": (
            f"N={agents}, {FIELD_M:g} m field, {speed:g} m/s unicycle ({TURN_RATE} rad/s), "
            f"2 zones, {seeds} seeds x {duration:g} s, min_separation {MIN_SEPARATION_M} m, "
            f"radius {ROBOT_RADIUS_M} m"
        ),
        "counts": counts,
        "min_distance_m": min(r.min_distance_m for r in results),
        "metric_free_with_zones": [round(r.metric_free, 6) for r in with_zones],
        "metric_without_zones": [round(r.metric_free, 6) for r in without],
        "metric_ratio_geomean": float(np.exp(np.mean(np.log(ratios)))),
        "planner_interventions_share": sum(r.interventions for r in with_zones)
        / (agents * (duration * 10 + 1) * seeds),
        "run_seconds_mean": float(np.mean([r.seconds for r in results])),
    }
    if dd_seeds:
        before, after = 60.0, 60.0
        dd_jobs = [
            (s, dd_agents, before, after, 1.0, dd_sigma, dd_weight, dd_keep_out)
            for s in range(dd_seeds)
        ]
        runs = _pool_map(dd_run, dd_jobs, processes)
        dt = 0.1
        per_seed = [halving_time(sliding, base, dt) for sliding, base in runs]
        mean_sliding = np.mean([sliding for sliding, _ in runs], axis=0)
        mean_base = float(np.mean([base for _, base in runs]))
        summary["dd"] = {
            "setup": (
                f"{dd_agents} rovers, {DD_FIELD_M:g} m field, 1 m/s, DD at the centre after "
                f"{before:g} s, sigma {dd_sigma}, weight {dd_weight}, radius {DD_RADIUS_M} m, "
                f"{DD_WINDOW_S:g} s window, {dd_seeds} seeds, planners on, keep-out "
                f"{dd_keep_out:g} sigma"
            ),
            "share_before": round(mean_base, 4),
            "share_after_10_20_30_60s": [
                round(float(mean_sliding[min(len(mean_sliding) - 1, round(t / dt) - 1)]), 4)
                for t in (10, 20, 30, 60)
            ],
            "halving_s_mean_curve": halving_time(mean_sliding, mean_base, dt),
            "halving_s_per_seed": per_seed,
        }
    summary["elapsed_s"] = round(time.perf_counter() - started, 1)
    summary["machine"] = machine_load()
    if json_out:
        typer.echo(json.dumps(summary))
        return
    typer.echo(f"bench ground: {summary['setup']}")
    for name, value in counts.items():
        typer.echo(f"  {name:28s} {value}")
    typer.echo(f"  {'min distance (m)':28s} {summary['min_distance_m']:.3f}")
    typer.echo(
        f"  metric on free space with zones / without: geomean ratio "
        f"{summary['metric_ratio_geomean']:.3f} (with {summary['metric_free_with_zones']}, "
        f"without {summary['metric_without_zones']})"
    )
    typer.echo(f"  planner intervened on {summary['planner_interventions_share']:.1%} of ticks")
    if "dd" in summary:
        dd = summary["dd"]
        typer.echo(f"DD timing: {dd['setup']}")
        typer.echo(
            f"  share within {DD_RADIUS_M} m: before {dd['share_before']}, after 10/20/30/60 s "
            f"{dd['share_after_10_20_30_60s']}; halved after {dd['halving_s_mean_curve']:.1f} s "
            f"(mean curve); per seed {dd['halving_s_per_seed']}"
        )
    typer.echo(f"  {summary['elapsed_s']} s, {summary['machine']}")
