"""`swarmctl bench bus`: the targets and the printed report, from the report's JSON alone
(so a saved `--json` report can be rendered again, and tested, without running daemons)."""

from __future__ import annotations

import math
from typing import Any

from tools.bench.bus_fleet import (
    CK_PUBLISH_HZ,
    TARGET_CK_BYTES_PER_S,
    TARGET_EVENT_P99_MS,
    TARGET_OVERRUN_PCT,
    TARGET_RSS_MB,
)

# -- the report -----------------------------------------------------------------------------


def target(
    name: str, value: float | None, limit: float, unit: str, op: str = "<", note: str = ""
) -> dict[str, Any]:
    passed = value is not None and (value < limit if op == "<" else value <= limit)
    out: dict[str, Any] = {
        "name": name,
        "value": value,
        "limit": limit,
        "op": op,
        "unit": unit,
        "pass": passed,
    }
    if note:
        out["note"] = note
    return out


def targets(report: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for phase in report["event_propagation"]:
        rate = phase["rate_hz"]
        tick = f"loop period {phase['tick_period_ms']:g} ms (events are taken between ticks)"
        out.append(
            target(
                f"event to every daemon's store, p99 @ {rate:g} Hz",
                phase["all_daemons_ms"]["store_write"]["p99"],
                TARGET_EVENT_P99_MS,
                "ms",
                note=tick,
            )
        )
        out.append(
            target(
                f"event to every daemon's phi (state), p99 @ {rate:g} Hz",
                phase["all_daemons_ms"]["phi_state"]["p99"],
                TARGET_EVENT_P99_MS,
                "ms",
                note=tick,
            )
        )
    load = report["load"]
    if load is not None:
        totals = load["per_agent_summary"]
        out.append(
            target(
                f"overrun ticks per daemon, worst of {load['daemons']} @ 10 Hz",
                totals["overrun_pct"]["max"],
                TARGET_OVERRUN_PCT,
                "%",
            )
        )
        out.append(
            target(
                f"RSS per daemon, worst of {load['daemons']}",
                totals["rss_mb"]["max"],
                TARGET_RSS_MB,
                "MB",
            )
        )
        # The worse of what arrived and payload x the configured rate (the daemons were
        # measured to publish c_k a little below the configured rate).
        ck_rate = max(totals["ck_bytes_per_s"]["max"], totals["ck_bytes_per_s_nominal"]["max"])
        out.append(
            target(
                f"c_k payload per agent @ {CK_PUBLISH_HZ:g} Hz, worst",
                ck_rate,
                TARGET_CK_BYTES_PER_S,
                "B/s",
                "<=",
                note="max of measured and payload x configured rate",
            )
        )
    return out


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def render_blackhole(phase: dict[str, Any] | None) -> list[str]:
    """The black-hole phase's lines (none when it did not run)."""
    if phase is None:
        return []
    store, phi = phase["live_daemons_ms"]["store_write"], phase["live_daemons_ms"]["phi_state"]
    caught = phase["caught_up_after_thaw_s"]
    return [
        "",
        f"one peer black-holed ({phase['black_hole']} frozen by SIGSTOP), "
        f"{phase['daemons'] - 1} live daemons, {phase['events']} events, ms from publish "
        f"until every live daemon has it (missing: {phase['missing']}):",
        f"  stored p50 {_fmt(store['p50'])} p99 {_fmt(store['p99'])}; "
        f"phi updated p50 {_fmt(phi['p50'])} p99 {_fmt(phi['p99'])}",
        "  the frozen daemon held every event "
        + ("never (within 30 s)" if caught is None else f"{caught:.2f} s after it was thawed"),
    ]


def render(report: dict[str, Any]) -> str:
    lines = [
        f"swarmctl bench bus: {report['machine']['cpus']} CPUs, zenoh "
        f"{report['machine']['zenoh']}, {report['total_s']:.0f} s"
    ]
    lines.extend(render_blackhole(report.get("blackhole")))
    for phase in report["event_propagation"]:
        lines.append("")
        lines.append(
            f"event propagation: {phase['daemons']} daemons @ {phase['rate_hz']:g} Hz "
            f"(state_publish_hz {phase['state_publish_hz']:g}: every tick, measured "
            f">= {phase['state_hz_measured_min']:g} Hz), {phase['events']} events, "
            f"ms from publish (missing: {phase['missing']})"
        )
        lines.append(f"  {'':<34}{'p50':>8}{'p99':>8}{'max':>8}   {'per daemon p50':>14}{'p99':>8}")
        names = {
            "store_write": "(a) written to the store (mtime)",
            "store_on_disk": "(a) on disk (fsync+rename, poll)",
            "phi_state": "(b) phi updated (first state)",
        }
        for key, label in names.items():
            every, each = phase["all_daemons_ms"][key], phase["per_daemon_ms"][key]
            lines.append(
                f"  {label:<34}{_fmt(every['p50']):>8}{_fmt(every['p99']):>8}"
                f"{_fmt(every['max']):>8}   {_fmt(each['p50']):>14}"
                f"{_fmt(each['p99']):>8}"
            )
        lines.append(
            f"  tick period {phase['tick_period_ms']:g} ms, tick work p50 "
            f"{_fmt(phase['tick_work_ms_p50'], 2)} ms, overruns "
            f"{_fmt(phase['overrun_pct'], 2)} %; c_k latency p50 "
            f"{_fmt(phase['ck_latency_ms']['p50'], 2)} / p99 "
            f"{_fmt(phase['ck_latency_ms']['p99'], 2)} ms"
        )
        parts = phase["breakdown_ms"]
        if parts is not None:
            names = {
                "tick_wait_and_wire": "tick wait + wire",
                "persist": "persist (fsync x2)",
                "recompose_and_control": "recompose phi + control",
                "state_publish": "state out",
            }
            lines.append(
                "  per daemon, from its log (p50/p99 ms): "
                + ", ".join(
                    f"{label} {_fmt(parts[key]['p50'])}/{_fmt(parts[key]['p99'])}"
                    for key, label in names.items()
                )
            )
        host = phase["host"]
        lines.append(
            f"  CPU (% of one core): fleet {host['fleet_cpu_pct']:.0f}, this process "
            f"{host['bench_cpu_pct']:.0f}, other processes {host['other_cpu_pct']:.0f}"
            f" (load avg {host['loadavg_1m_start']:.1f} at start)"
        )
    load = report["load"]
    if load is not None:
        lines.append("")
        lines.append(
            f"load: {load['daemons']} daemons @ 10 Hz (c_k {CK_PUBLISH_HZ:g} Hz, state "
            f"10 Hz) for {load['seconds']:.0f} s on {load['cpus']} CPUs; fleet CPU "
            f"{load['host']['fleet_cpu_pct']:.0f} % of one core, this process "
            f"{load['host']['bench_cpu_pct']:.1f} %, other processes "
            f"{load['host']['other_cpu_pct']:.0f} % (load avg "
            f"{load['host']['loadavg_1m_start']:.1f} at start)"
        )
        lat = load["ck_latency_ms"]
        lines.append(
            f"  c_k one-way latency (arrival - CkUpdate.time, {lat['count']} samples): "
            f"p50 {_fmt(lat['p50'], 2)} ms, p99 {_fmt(lat['p99'], 2)} ms, max "
            f"{_fmt(lat['max'], 2)} ms"
        )
        has_tcp = any("tcp_sent_bytes_per_s" in e for e in load["per_agent"].values())
        lines.append(
            f"  {'agent':<6}{'cpu%':>6}{'rss MB':>8}{'ticks':>7}{'overr':>6}"
            f"{'overr%':>7}{'ck B':>6}{'ck Hz':>6}{'ck B/s':>8}{'st B':>6}{'st Hz':>6}"
            f"{'st B/s':>8}" + (f"{'tcp B/s':>9}" if has_tcp else "")
        )
        for agent, e in load["per_agent"].items():
            lines.append(
                f"  {agent:<6}{_fmt(e['cpu_pct']):>6}{_fmt(e['rss_mb']):>8}{e['ticks']:>7}"
                f"{e['overruns']:>6}{_fmt(e['overrun_pct'], 2):>7}"
                f"{_fmt(e['ck_payload_bytes'], 0):>6}{_fmt(e['ck_hz'], 2):>6}"
                f"{_fmt(e['ck_bytes_per_s'], 0):>8}{_fmt(e['state_payload_bytes'], 0):>6}"
                f"{_fmt(e['state_hz'], 1):>6}{_fmt(e['state_bytes_per_s'], 0):>8}"
                + (f"{_fmt(e.get('tcp_sent_bytes_per_s'), 0):>9}" if has_tcp else "")
            )
    lines.append("")
    lines.append("targets")
    for t in report["targets"]:
        verdict = "PASS" if t["pass"] else "FAIL"
        lines.append(
            f"  {verdict}  {t['name']}: {_fmt(t['value'], 1)} {t['unit']} "
            f"({t['op']} {t['limit']:g})"
        )
    for note in report["notes"]:
        lines.append(f"note: {note}")
    return "\n".join(lines)


def notes(report: dict[str, Any]) -> list[str]:
    notes = [
        "a daemon wakes for an event or command the moment Zenoh delivers it (it does "
        "not wait for its next tick): it persists it, recomposes phi and publishes its "
        "state at once. What is left is the wire, the GIL and two fsyncs per event; the "
        "per-daemon breakdown comes from the daemons' log lines (1 ms resolution).",
        "c_k latency counts from the sender's tick start (CkUpdate.time), so it includes "
        "the sender's control step as well as the wire.",
    ]
    slow = [
        p
        for p in report["event_propagation"]
        if p["all_daemons_ms"]["phi_state"]["p99"] is not None
        and p["all_daemons_ms"]["phi_state"]["p99"] >= TARGET_EVENT_P99_MS
    ]
    fast = [
        p
        for p in report["event_propagation"]
        if p["all_daemons_ms"]["phi_state"]["p99"] is not None
        and p["all_daemons_ms"]["phi_state"]["p99"] < TARGET_EVENT_P99_MS
    ]
    phases = [*report["event_propagation"], *([report["load"]] if report["load"] else [])]
    busy = [p for p in phases if p["host"]["other_cpu_pct"] > 20.0]
    if busy:
        worst = max(p["host"]["other_cpu_pct"] for p in busy)
        notes.append(
            f"other processes on this machine used up to {worst:.0f} % of one core "
            "during the run: latencies and overruns are inflated by them."
        )
    for phase in report["event_propagation"]:
        if (phase["overrun_pct"] or 0.0) > TARGET_OVERRUN_PCT:
            notes.append(
                f"at {phase['rate_hz']:g} Hz the {phase['daemons']} daemons overran "
                f"{phase['overrun_pct']:.1f} % of their ticks: this machine's "
                f"{report['machine']['cpus']} CPUs are saturated, so that phase "
                "measures CPU contention, not the bus."
            )
    estimate = report.get("estimated_rate_for_target_hz")
    if estimate is not None and slow:
        notes.append(
            f"estimate: beyond the tick wait, (b) costs p99 {estimate['fixed_ms_p99']:g} "
            f"ms at {estimate['from_rate_hz']:g} Hz (persist + recompose/control + "
            f"state out: the stages' p99s summed, a conservative bound measured "
            f"under this run's host load), so with a CPU per daemon a loop of >= "
            f"{estimate['rate_hz']:g} Hz would bring (b) p99 under "
            f"{TARGET_EVENT_P99_MS:g} ms."
        )
    if slow and fast:
        slow_rates = ", ".join(f"{p['rate_hz']:g}" for p in slow)
        fast_rates = ", ".join(f"{p['rate_hz']:g}" for p in fast)
        notes.append(
            f"the {TARGET_EVENT_P99_MS:g} ms p99 is out of reach at {slow_rates} Hz "
            f"by the tick alone; at {fast_rates} Hz it is met."
        )
    return notes


def estimate_rate(phases: list[dict[str, Any]]) -> dict[str, float] | None:
    """The loop rate at which (b) would meet its target if nothing but the tick wait changed:
    1 / (target - the other stages' summed p99s), from the first (slowest) phase's breakdown."""
    if not phases or phases[0]["breakdown_ms"] is None:
        return None
    parts = phases[0]["breakdown_ms"]
    fixed = sum(parts[k]["p99"] for k in ("persist", "recompose_and_control", "state_publish"))
    if fixed >= TARGET_EVENT_P99_MS:
        return None
    return {
        "from_rate_hz": phases[0]["rate_hz"],
        "fixed_ms_p99": round(fixed, 1),
        "rate_hz": math.ceil(1e3 / (TARGET_EVENT_P99_MS - fixed)),
    }
