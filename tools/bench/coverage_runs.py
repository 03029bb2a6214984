"""Score finished `swarmctl sim` runs (in-process or `--daemons`) against the centralized
oracle, with the independent metric (`tools.bench.coverage_metric`).

    python -m tools.bench.coverage_runs RUN_DIR [RUN_DIR ...]

Each RUN_DIR is a `swarmctl sim` output folder of a benchmark target (uniform, bimodal,
ee-dd). For each run: whether trajectories.csv has one row per agent per tick, and E/E_oracle
three ways, the oracle run from the scenario's starts and seed:

- `ticks`: the metric on the rows as written (one sample per tick), as `bench coverage` does;
- `dense`: both paths with 10 samples per tick, linear between the rows;
- `own`: (`--daemons` only) the daemons' own states (daemons/states.csv, each at its tick's
  time) at 10 samples per tick against the dense oracle: the path the vehicles drove.
  Through a stall (two states one tick count apart, or two when the state of the tick the
  process stopped in was lost, further apart in time than a tick) the
  vehicle held its last command: the path is dead-reckoned from the state before the stall
  along the velocity the state after shows (after the state before's, until the stalled
  tick's command reached the vehicle), mirrored at the walls (`agents.held_path`), where
  that meets the state after; a straight line across read a 5-s stall of a moving robot as 5 s
  parked, and scored 7x the true path.
- `stalled`: for a run with `stall` steps (`swarmctl sim --stall`), `own` (or `dense`
  in-process) against the oracle with the same stalls: the oracle's agents hold their
  velocity through them. The stall's own cost is the oracle's too; this ratio is what the
  swarm lost beyond it.

A path sampled once per tick scores differently at another phase: both our law and the
oracle place their tick samples well and the path between them less so (in-process, seed
0-2, E at the midpoints of the ticks is 1.4-8x E at the ticks, for both). A daemon's ticks
are not the run's, so its rows are such a resampling: `dense` and `own` compare like with
like. Geometric means over runs per target with a bootstrap 95% CI, as `bench coverage`.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from tools.bench.coverage import TARGETS, geometric_ratio
from tools.bench.coverage_metric import Array, IndependentMetric, oracle_smc

SAMPLES_PER_TICK = 10


def densify(path: Array, samples: int = SAMPLES_PER_TICK) -> Array:
    """(T, 2) samples -> ((T - 1) * samples + 1, 2), linear between consecutive samples."""
    if path.shape[0] < 2 or samples < 1:
        raise ValueError(f"need >= 2 samples and samples >= 1, got {path.shape}, {samples}")
    a, b = path[:-1], path[1:]
    s = np.linspace(0.0, 1.0, samples, endpoint=False)
    inner = a[:, None, :] * (1.0 - s)[None, :, None] + b[:, None, :] * s[None, :, None]
    return np.vstack([inner.reshape(-1, 2), path[-1:]])


def _rows(path: Path, dt: float) -> dict[str, dict[int, tuple[float, float]]]:
    rows: dict[str, dict[int, tuple[float, float]]] = defaultdict(dict)
    with path.open(encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            rows[row["agent"]][round(float(row["t"]) / dt)] = (float(row["x"]), float(row["y"]))
    return rows


def _through_stalls(v: Array, dt: float) -> Array:
    """(S, 7) states (t, x, y, ticks, heading, speed, last tick ms) by time, with points added
    inside each stall along the held velocity (`agents.held_path`)."""
    from agents.held_path import held_path

    rows = [v[:1]]
    for before, after in itertools.pairwise(v):
        gap = after[0] - before[0]
        ran = after[3] - before[3]  # ticks: 1, or 2 when the stalled tick's state was lost
        if gap > 1.5 * dt and ran in (1, 2):
            # From the state before: its velocity until the stalled tick's command reached
            # the vehicle (within that tick's duration, which the state after reports, and
            # within a period, as the core assumes), then that command, held to the end.
            # The state after shows it mirrored by the walls met since: each axis's sign
            # is tried, the best-fitting path kept.
            early = before[5] * np.array([math.cos(before[4]), math.sin(before[4])])
            late = after[5] * np.array([math.cos(after[4]), math.sin(after[4])])
            tolerance = 0.02 + 2.0 * dt * after[5]
            path = None
            best = math.inf
            for signs in ((1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)):
                found = held_path(
                    before[1:3],
                    late * np.array(signs),
                    after[1:3],
                    gap,
                    dt,
                    (1.0, 1.0),
                    tolerance,
                    before=early,
                    switch_by=min(1e-3 * after[6], dt) + (ran - 1) * dt,
                )
                if found is not None:
                    miss = float(np.hypot(*(found[-1] - after[1:3])))
                    # The bend spread along the path: the straightest fit wins.
                    bend = float(np.abs(np.diff(found, 2, axis=0)).sum())
                    if bend + miss < best:
                        path, best = found, bend + miss
            if path is not None:
                inner = path[1:-1]
                times = before[0] + np.linspace(0.0, gap, path.shape[0])[1:-1]
                block = np.zeros((inner.shape[0], v.shape[1]))
                block[:, 0], block[:, 1:3] = times, inner
                rows.append(block)
        rows.append(after[None, :])
    return np.vstack(rows)


def _own_path(states: Path, duration: float, dt: float) -> list[Array]:
    """Each daemon's states at dt / SAMPLES_PER_TICK over the run: linear between them, and
    through its stalls along the held command (`_through_stalls`)."""
    raw: dict[str, list[tuple[float, ...]]] = defaultdict(list)
    with states.open(encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            fields = [row["t"], row["x"], row["y"]]
            fields += [row.get(k) or "nan" for k in ("ticks", "heading", "speed")]
            # How long the tick before took (older runs: unknown, taken as one tick).
            fields.append(row.get("last_tick_ms") or str(1e3 * dt))
            raw[row["agent"]].append(tuple(float(f) for f in fields))
    grid = np.arange(round(duration / dt) * SAMPLES_PER_TICK + 1) * (dt / SAMPLES_PER_TICK)
    out = []
    for _, samples in sorted(raw.items()):
        v = np.array(sorted(samples))
        if np.all(np.isfinite(v)):
            v = _through_stalls(v, dt)
        out.append(
            np.stack([np.interp(grid, v[:, 0], v[:, 1]), np.interp(grid, v[:, 0], v[:, 2])], 1)
        )
    return out


def score_run(folder: Path, metric: IndependentMetric) -> dict[str, object]:
    """One run's row check and E/E_oracle ratios. Raises ValueError for a non-benchmark run."""
    from tools.sim.inprocess import resolve_agents
    from tools.sim.scenario import load_scenario

    summary = json.loads((folder / "summary.json").read_text())
    target = summary["scenario"]
    if target not in TARGETS:
        raise ValueError(f"{folder}: scenario {target!r} is not a benchmark target {TARGETS}")
    dt, duration, seed = float(summary["dt"]), float(summary["duration"]), int(summary["seed"])
    agents = len(summary["agents"])
    scenario = load_scenario(target).with_agents(agents)
    scenario = scenario.model_copy(update={"seed": seed, "duration": duration, "dt": dt})
    speed = scenario.swarm.dynamics.speed
    starts = np.array([a.start for a in resolve_agents(scenario)])
    oracle = oracle_smc(metric, target, starts, duration, dt, speed)
    rows = _rows(folder / "trajectories.csv", dt)
    ticks = round(duration / dt) + 1
    paths = [np.array([by[t] for t in sorted(by)]) for _, by in sorted(rows.items())]
    oracle_dense = metric.error([densify(p) for p in oracle], target)
    result: dict[str, object] = {
        "run": str(folder),
        "target": target,
        "seed": seed,
        "agents": agents,
        "rows_per_agent": sorted({len(by) for by in rows.values()}),
        "ticks": ticks,
        "ticks_without_rows": sum(
            1 for t in range(ticks) if not any(t in by for by in rows.values())
        ),
        "ticks_ratio": metric.error(paths, target) / metric.error(oracle, target),
        "dense_ratio": metric.error([densify(p) for p in paths], target) / oracle_dense,
        "notes": [note["text"] for note in summary.get("notes", [])],
    }
    states = folder / "daemons" / "states.csv"
    own = None
    if states.exists():
        own = metric.error(_own_path(states, duration, dt), target)
        result["own_ratio"] = own / oracle_dense
    stalls = summary.get("stalls") or []
    if stalls:
        index = {a.id: i for i, a in enumerate(resolve_agents(scenario))}
        held = [(float(at), float(length), index.get(who)) for at, length, who in stalls]
        stalled = oracle_smc(metric, target, starts, duration, dt, speed, held)
        ours = own if own is not None else metric.error([densify(p) for p in paths], target)
        result["stalled_ratio"] = ours / metric.error([densify(p) for p in stalled], target)
    return result


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    metric = IndependentMetric()
    by_target: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for name in argv:
        try:
            result = score_run(Path(name), metric)
        except (OSError, ValueError, KeyError) as error:
            print(f"coverage_runs: {name}: {error}", file=sys.stderr)
            return 2
        kinds = [k for k in ("ticks", "dense", "own", "stalled") if f"{k}_ratio" in result]
        shown = "  ".join(f"{k} {result[f'{k}_ratio']:.2f}" for k in kinds)
        print(
            f"{result['target']:<8} seed {result['seed']:<3} N={result['agents']:<3} "
            f"rows/agent {result['rows_per_agent']} of {result['ticks']}, ticks without rows "
            f"{result['ticks_without_rows']}; E/E_oracle {shown}"
            + (f"  ({'; '.join(result['notes'])})" if result["notes"] else "")  # type: ignore[arg-type]
        )
        for k in kinds:
            ratio = result[f"{k}_ratio"]
            assert isinstance(ratio, float)
            by_target[k][str(result["target"])].append(ratio)
            by_target[k]["all"].append(ratio)
    for kind, targets in by_target.items():
        parts = []
        for target, ratios in targets.items():
            centre, low, high = geometric_ratio(ratios)
            ci = f" [{low:.2f}, {high:.2f}]" if math.isfinite(low) else ""
            parts.append(f"{target} {centre:.2f}{ci} (n={len(ratios)})")
        print(f"geometric mean, {kind}: " + "; ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
