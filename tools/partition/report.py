"""What a partition run showed: detection and convergence times, losses, half-connections.

Pure functions over what the harness recorded (observer samples, marks, store checks), so a
run's `observer.jsonl` can be re-analysed without namespaces.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from tools.partition.harness import STATE_FRESH_S, Harness
from tools.partition.marks import Mark, StoreCheck
from tools.partition.scenario import NETWORK_ACTIONS, Scenario

STALL_LAG_S = 1.0
UNITLESS = frozenset({"events and commands lost", "ticks missed in a row"})


def _replay(samples: list[dict[str, Any]]) -> Iterator[tuple[float, dict[str, dict[str, Any]]]]:
    """(time, newest state per agent) after each sample, in time order."""
    latest: dict[str, dict[str, Any]] = {}
    for sample in samples:
        latest[sample["agent"]] = sample
        yield sample["t"], latest


def _holds(key: str, spec: Any, mark: Mark, latest: dict[str, dict[str, Any]]) -> bool:
    since = max(mark.t, mark.expect.get("fresh_from", mark.t))

    def state(agent: str) -> dict[str, Any] | None:
        s = latest.get(agent)
        return s if s is not None and s["t"] >= since else None

    if key in ("separated", "reverse"):
        return all((s := state(a)) is not None and b not in s["peers"] for a, b in spec)
    if key == "joined":
        return all((s := state(a)) is not None and b in s["peers"] for a, b in spec)
    if key == "events":
        return all((s := state(a)) is not None and s["events_known"] >= n for a, n in spec.items())
    if key == "commands":
        return all((s := state(a)) is not None and s["command_id"] == c for a, c in spec.items())
    return True


CHECKED = ("separated", "joined", "events", "commands", "reverse")


def mark_times(mark: Mark, samples: list[dict[str, Any]]) -> dict[str, float | None]:
    """Seconds from the mark until each expectation first held (None: never)."""
    pending = {k: v for k, v in mark.expect.items() if k in CHECKED and v}
    took: dict[str, float | None] = dict.fromkeys(pending)
    for t, latest in _replay(samples):
        if t < mark.t or not pending:
            if not pending:
                break
            continue
        for key in list(pending):
            if _holds(key, pending[key], mark, latest):
                took[key] = t - mark.t
                del pending[key]
    return took


def half_connections(
    samples: list[dict[str, Any]], t0: float, end: float
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Intervals during which one agent counted another that did not count it back.

    Only judged while both agents' states are fresh (a silent agent is not half-connected,
    it is gone). Returns (closed intervals, intervals still open at `end`).
    """
    open_since: dict[tuple[str, str], tuple[float, str]] = {}
    closed: list[dict[str, Any]] = []
    for t, latest in _replay(samples):
        agents = sorted(a for a, s in latest.items() if t - s["t"] <= STATE_FRESH_S)
        fresh = set(agents)
        for pair in list(open_since):
            if not fresh >= set(pair):
                start, who = open_since.pop(pair)
                closed.append(
                    {"pair": list(pair), "from": start - t0, "seconds": t - start, "counting": who}
                )
        for i, a in enumerate(agents):
            for b in agents[i + 1 :]:
                ab = b in latest[a]["peers"]
                ba = a in latest[b]["peers"]
                pair = (a, b)
                if ab != ba:
                    open_since.setdefault(pair, (t, a if ab else b))
                elif pair in open_since:
                    start, who = open_since.pop(pair)
                    closed.append(
                        {"pair": [a, b], "from": start - t0, "seconds": t - start, "counting": who}
                    )
    still = [
        {"pair": list(p), "from": s - t0, "seconds": end - s, "counting": who}
        for p, (s, who) in open_since.items()
    ]
    return closed, still


def agent_health(samples: list[dict[str, Any]], rate_hz: float) -> dict[str, dict[str, Any]]:
    """Per agent: worst tick lag (a stall shows as seconds without ticks), overruns."""
    out: dict[str, dict[str, Any]] = {}
    previous: dict[str, dict[str, Any]] = {}
    for sample in samples:
        agent = sample["agent"]
        info = out.setdefault(
            agent, {"max_lag_s": 0.0, "overruns": 0, "samples": 0, "restarts": 0, "max_rejected": 0}
        )
        info["samples"] += 1
        info["max_rejected"] = max(info["max_rejected"], sample["rejected"])
        before = previous.get(agent)
        if before is not None:
            if sample["ticks"] < before["ticks"]:
                info["restarts"] += 1  # a new process: its counters start again
            else:
                # The daemon stamps each state at its tick: the sender's clock times the
                # loop itself, free of delivery jitter and of the observer's own scheduling.
                clock = "sent" if "sent" in sample and "sent" in before else "t"
                dt = sample[clock] - before[clock]
                lag = dt - (sample["ticks"] - before["ticks"]) / rate_hz
                info["max_lag_s"] = max(info["max_lag_s"], lag)
                info["overruns"] += sample["overruns"] - before["overruns"]
        previous[agent] = sample
    return out


def window_coverage(
    samples: list[dict[str, Any]], start: float, end: float, settle: float
) -> dict[str, dict[str, Any]]:
    """Per agent, between `start + settle` and `end`: tick rate, metric, whom it counted."""
    per: dict[str, list[dict[str, Any]]] = {}
    for sample in samples:
        if start + settle <= sample["t"] <= end:
            per.setdefault(sample["agent"], []).append(sample)
    out = {}
    for agent, items in per.items():
        first, last = items[0], items[-1]
        dt = last["t"] - first["t"]
        metrics = [s["metric"] for s in items]
        out[agent] = {
            "tick_rate_hz": (last["ticks"] - first["ticks"]) / dt if dt > 0 else 0.0,
            "metric_first": first["metric"],
            "metric_last": last["metric"],
            "metric_max": max(metrics),
            "finite": all(math.isfinite(m) for m in metrics),
            "counted": sorted({p for s in items for p in s["peers"]}),
            "counted_last": last["peers"],
        }
    return out


def store_losses(
    stores: list[StoreCheck], running: set[str], events: set[str], commands: dict[str, str]
) -> dict[str, Any]:
    missing_events = {s.agent: sorted(events - set(s.events)) for s in stores if s.agent in running}
    missing_commands = {
        s.agent: sorted(op for op, cid in commands.items() if s.commands.get(op) != cid)
        for s in stores
        if s.agent in running
    }
    return {
        "events_lost": sum(len(v) for v in missing_events.values()),
        "commands_lost": sum(len(v) for v in missing_commands.values()),
        "missing_events": {a: v for a, v in missing_events.items() if v},
        "missing_commands": {a: v for a, v in missing_commands.items() if v},
        "undecodable": {s.agent: s.undecodable for s in stores if s.undecodable},
        "agents_checked": sorted(running),
    }


def analyze(harness: Harness) -> dict[str, Any]:
    scenario: Scenario = harness.scenario
    assert harness.t0 is not None
    end = harness.end_t or (harness.samples[-1]["t"] if harness.samples else harness.t0)
    samples = sorted(harness.samples, key=lambda s: s["t"])
    marks = sorted(harness.marks, key=lambda m: m.t)
    steps = []
    for index, mark in enumerate(marks):
        entry: dict[str, Any] = {"t": round(mark.rel, 3), "do": mark.do, "detail": mark.detail}
        if mark.error:
            entry["error"] = mark.error
        else:
            took = mark_times(mark, samples)
            entry["took_s"] = {k: (None if v is None else round(v, 3)) for k, v in took.items()}
            following = next((m for m in marks[index + 1 :] if m.do in NETWORK_ACTIONS), None)
            entry["next_step_after_s"] = (
                None if following is None else round(following.t - mark.t, 3)
            )
        if mark.do == "split":
            heal = next((m for m in marks[index + 1 :] if m.do == "heal"), None)
            entry["coverage"] = window_coverage(
                samples, mark.t, heal.t if heal else end, settle=scenario.peer_timeout_s
            )
        steps.append(entry)
    closed, still = half_connections(samples, harness.t0, end)
    limit = scenario.half_limit
    running_end = {a for a, d in harness.daemons.items() if d.running}
    health = agent_health(samples, scenario.rate_hz)
    losses = store_losses(
        harness.stores, running_end, harness.expected_events, harness.expected_commands
    )
    return {
        "scenario": scenario.name,
        "agents": harness.agents,
        "lease_ms": scenario.lease_ms,
        "peer_timeout_s": scenario.peer_timeout_s,
        "duration_s": round(end - harness.t0, 3),
        "netem": harness.network.netem if harness.network else None,
        "steps": steps,
        "half_connected": {
            "limit_s": limit,
            "longest_s": round(max((i["seconds"] for i in closed + still), default=0.0), 3),
            "over_limit": [i for i in closed if i["seconds"] > limit],
            "stuck": [i for i in still if i["seconds"] > limit],
        },
        "health": health,
        "rate_hz": scenario.rate_hz,
        "promises": dict(scenario.promises),
        "crashes": dict(harness.crashes),
        "stores": losses,
        "samples": len(samples),
    }


def failures(result: dict[str, Any]) -> list[str]:
    """Why a run failed; empty when every promise held."""
    out = []
    for step in result["steps"]:
        if step.get("error"):
            out.append(f"t={step['t']:g} {step['detail']}: {step['error']}")
            continue
        for key, value in step.get("took_s", {}).items():
            if value is None and key != "reverse":
                out.append(f"t={step['t']:g} {step['detail']}: '{key}' never held")
    half = result["half_connected"]
    for item in half["over_limit"] + half["stuck"]:
        out.append(
            f"{item['pair'][0]}-{item['pair'][1]} half-connected for "
            f"{item['seconds']:.1f} s from t={item['from']:.1f} (only "
            f"{item['counting']} counted the other)"
        )
    out += broken_promises(result)
    for agent, code in result["crashes"].items():
        out.append(f"{agent} crashed (exit {code})")
    for agent, info in result["health"].items():
        if info["max_lag_s"] > STALL_LAG_S:
            out.append(f"{agent} stalled: {info['max_lag_s']:.1f} s without ticks")
    stores = result["stores"]
    if stores["events_lost"]:
        out.append(f"{stores['events_lost']} events lost: {stores['missing_events']}")
    if stores["commands_lost"]:
        out.append(f"{stores['commands_lost']} commands lost: {stores['missing_commands']}")
    if stores["undecodable"]:
        out.append(f"undecodable store files: {stores['undecodable']}")
    return out


def missed_ticks(lag_s: float, rate_hz: float) -> int:
    """Tick slots a loop let pass without a tick, from its worst lag behind its schedule
    (measured on the daemon's own clock: a tick one period late means one slot missed)."""
    return max(0, math.floor(lag_s * rate_hz + 1e-6))


def broken_promises(result: dict[str, Any]) -> list[str]:
    """The scenario's promises (`Scenario.promises`) that this run did not keep."""
    out = []
    promises: dict[str, float] = result.get("promises", {})
    for name, bound in promises.items():
        kind, _, measure = name.partition(".")
        if kind == "loop":
            for agent, info in result["health"].items():
                missed = missed_ticks(info["max_lag_s"], result["rate_hz"])
                if missed > bound:
                    out.append(f"{agent} missed {missed} ticks in a row (promise: {bound:g})")
            continue
        for step in result["steps"]:
            took = step.get("took_s", {}).get(measure)
            if step["do"] == kind and took is not None and took > bound:
                out.append(
                    f"t={step['t']:g} {step['detail']}: {measure} took {took:.2f} s "
                    f"(promise: {bound:g} s)"
                )
    return out


def _took_text(step: dict[str, Any]) -> str:
    if step.get("error"):
        return f"FAILED: {step['error']}"
    took = step.get("took_s", {})
    names = {
        "separated": "detected",
        "joined": "joined",
        "events": "events",
        "commands": "command",
        "reverse": "reverse dropped",
    }
    parts = [f"{names[k]} {'never' if v is None else f'{v:.2f} s'}" for k, v in took.items()]
    return ", ".join(parts) or "-"


def format_report(result: dict[str, Any]) -> str:
    lines = [
        f"partition run {result['scenario']}: {len(result['agents'])} agents, "
        f"{result['duration_s']:.1f} s, lease {result['lease_ms']} ms, peer timeout "
        f"{result['peer_timeout_s']:g} s, netem {'yes' if result['netem'] else 'no'}"
    ]
    for step in result["steps"]:
        lines.append(f"  t={step['t']:6.2f}  {step['detail']:<46} {_took_text(step)}")
        for agent, cov in sorted(step.get("coverage", {}).items()):
            lines.append(
                f"           {agent}: {cov['tick_rate_hz']:.1f} ticks/s, metric "
                f"{cov['metric_first']:.3g} -> {cov['metric_last']:.3g} (max "
                f"{cov['metric_max']:.3g}), counted {','.join(cov['counted']) or '-'}"
            )
    half = result["half_connected"]
    lines.append(
        f"  half-connected: longest {half['longest_s']:.2f} s; "
        f"{len(half['over_limit'])} over {half['limit_s']:.1f} s; "
        f"{len(half['stuck'])} stuck at the end"
    )
    stores = result["stores"]
    lines.append(
        f"  stores of {','.join(stores['agents_checked'])}: events lost "
        f"{stores['events_lost']}, commands lost {stores['commands_lost']}, "
        f"undecodable files {sum(len(v) for v in stores['undecodable'].values())}"
    )
    worst = max((i["max_lag_s"] for i in result["health"].values()), default=0.0)
    overruns = sum(i["overruns"] for i in result["health"].values())
    lines.append(
        f"  crashes: {len(result['crashes'])}; worst tick lag {worst:.2f} s; overruns {overruns}"
    )
    problems = failures(result)
    lines.append("  RESULT: ok" if not problems else "  RESULT: FAILED")
    lines.extend(f"    - {p}" for p in problems)
    return "\n".join(lines)


def format_repeats(results: list[dict[str, Any]], failed: int, runs: int) -> str:
    """Min / median / max over repeated runs of every time the reports measured (per step
    and what was measured), the worst loop lag and what was lost, and how many runs held."""
    import statistics

    figures: dict[str, list[float]] = {}
    never: dict[str, int] = {}
    for result in results:
        seen: dict[str, int] = {}
        for step in result["steps"]:
            index = seen.get(step["do"], 0)
            seen[step["do"]] = index + 1
            label = step["do"] if index == 0 else f"{step['do']} #{index + 1}"
            for what, took in (step.get("took_s") or {}).items():
                name = f"{label}: {what}"
                if took is None:
                    never[name] = never.get(name, 0) + 1
                else:
                    figures.setdefault(name, []).append(float(took))
        lags = [info["max_lag_s"] for info in result["health"].values()]
        figures.setdefault("worst tick lag", []).append(max(lags, default=0.0))
        missed = [missed_ticks(lag, result.get("rate_hz", 10.0)) for lag in lags]
        figures.setdefault("ticks missed in a row", []).append(float(max(missed, default=0)))
        figures.setdefault("half-connected longest", []).append(
            float(result["half_connected"]["longest_s"])
        )
        stores = result["stores"]
        lost = stores["events_lost"] + stores["commands_lost"]
        figures.setdefault("events and commands lost", []).append(float(lost))
    lines = [f"{runs - failed} of {runs} runs held every promise"]
    for name in sorted(figures):
        values = sorted(figures[name])
        missing = f", never in {never[name]}" if name in never else ""
        unit = "" if name in UNITLESS else " s"
        lines.append(
            f"  {name:40s} min {values[0]:6.2f}  median {statistics.median(values):6.2f}  "
            f"max {values[-1]:6.2f}{unit} over {len(values)} runs{missing}"
        )
    for name in sorted(set(never) - set(figures)):
        lines.append(f"  {name:40s} never, in {never[name]} runs")
    return "\n".join(lines)
