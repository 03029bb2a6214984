"""`swarmctl bench bus --sweep 4,8,16,32`: how a daemon's cost grows with the fleet's size.

For each N, a fresh fleet of N daemons at 10 Hz runs the load window of `bus_phases.run_load`
with nobody watching (the observer hears the 1 Hz sync states, as a peer does), and per
daemon we keep: CPU % of one core, RSS, tick overruns, the messages and payload bytes it took
from the bus per second (its own counters, `LoopStats.received`) and the bytes its TCP
sockets sent per second (kernel counters). The slope of each against N (least squares) is
what one more robot costs every robot.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench.bus_fleet import READY_TIMEOUT_S
from tools.bench.bus_phases import run_load
from tools.errors import UserError

COLUMNS = (
    ("cpu_pct", "CPU %/daemon"),
    ("cpu_ms_per_tick", "CPU ms/tick"),
    ("rss_mb", "RSS MB"),
    ("uss_mb", "unique MB"),
    ("overrun_pct", "overrun %"),
    ("received_hz", "msgs in/s"),
    ("received_bytes_per_s", "payload B in/s"),
    ("tcp_sent_bytes_per_s", "TCP B out/s"),
)


def parse_counts(text: str) -> list[int]:
    """ "4,8,16,32" -> [4, 8, 16, 32]; raises ValueError naming a bad entry."""
    counts = []
    for part in text.split(","):
        part = part.strip()
        if not part.isdigit() or not 2 <= int(part) <= 64:
            raise ValueError(f"--sweep wants daemon counts in [2, 64] like 4,8,16,32, got {part!r}")
        counts.append(int(part))
    if len(set(counts)) < 2:
        raise ValueError("--sweep wants at least two different daemon counts")
    return sorted(set(counts))


def run_sweep(
    root: Path, counts: Sequence[int], seconds: float, say: Callable[[str], None]
) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    for count in counts:
        say(f"sweep: {count} daemons @ 10 Hz for {seconds:g} s, nobody watching")
        try:
            # Starting N Python processes on a shared 2-core machine takes a while.
            load = run_load(
                root / f"sweep-{count}",
                count,
                seconds,
                watch=False,
                ready_timeout=max(READY_TIMEOUT_S, 6.0 * count),
            )
        except UserError as err:
            say(f"sweep: {count} daemons failed: {str(err).splitlines()[0]}")
            rows.append({"daemons": count, "error": str(err).splitlines()[0]})
            continue
        means = load["per_agent_summary"]
        row: dict[str, Any] = {"daemons": count}
        for name, _ in COLUMNS:
            row[name] = means[name]["mean"] if name in means else None
        row["cpu_pct_max"] = means["cpu_pct"]["max"]
        row["rss_mb_max"] = means["rss_mb"]["max"]
        row["overrun_pct"] = (
            round(100.0 * load["overruns"] / load["ticks"], 3) if load["ticks"] else None
        )
        row["host"] = load["host"]
        rows.append(row)
        say("sweep: " + ", ".join(f"{k} {v}" for k, v in row.items() if k != "host"))
    return {"seconds": seconds, "rows": rows, "slope_per_daemon": slopes(rows)}


MAX_FIT_OVERRUN_PCT = 5.0
"""A fleet that overran more of its ticks than this was starved of CPU (it publishes and
takes less than it would): it is left out of the fit, unless fewer than two sizes remain."""


def fitted_rows(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The sizes the slopes are fitted over: those that ran, and kept their rate."""
    ran = [r for r in rows if "error" not in r]
    kept = [r for r in ran if (r.get("overrun_pct") or 0.0) < MAX_FIT_OVERRUN_PCT]
    return kept if len(kept) >= 2 else ran


def slopes(rows: Sequence[dict[str, Any]]) -> dict[str, float | None]:
    """Least-squares slope of each column against N (its unit per added daemon), over
    `fitted_rows`."""
    out: dict[str, float | None] = {}
    for name, _ in COLUMNS:
        points = [(r["daemons"], r[name]) for r in fitted_rows(rows) if r.get(name) is not None]
        if len(points) < 2:
            out[name] = None
            continue
        n, v = np.asarray(points, dtype=np.float64).T
        out[name] = round(float(np.polyfit(n, v, 1)[0]), 4)
    return out


def render_sweep(sweep: dict[str, Any]) -> str:
    head = f"{'N':>4} " + " ".join(f"{label:>15}" for _, label in COLUMNS)
    head += f" {'load 1m':>8} {'host CPU %':>10} {'others CPU %':>12}"
    lines = [
        f"sweep: per daemon, mean over the fleet, {sweep['seconds']:g} s window each,"
        " nobody watching",
        head,
    ]
    for row in sweep["rows"]:
        if "error" in row:
            lines.append(f"{row['daemons']:>4} failed: {row['error']}")
            continue
        cells = " ".join(
            f"{'-' if row.get(name) is None else format(row[name], '.2f'):>15}"
            for name, _ in COLUMNS
        )
        host = row["host"]
        load = (
            f"{host['loadavg_1m_end']:>8.2f} {host['host_cpu_pct']:>10.1f}"
            f" {host['other_cpu_pct']:>12.1f}"
        )
        lines.append(f"{row['daemons']:>4} {cells} {load}")
    slope = sweep["slope_per_daemon"]
    lines.append(
        "slope "
        + " ".join(
            f"{'-' if slope[name] is None else format(slope[name], '.3f'):>15}"
            for name, _ in COLUMNS
        )
        + "   (per added daemon, fitted over N = "
        + ", ".join(str(r["daemons"]) for r in fitted_rows(sweep["rows"]))
        + ")"
    )
    return "\n".join(lines)
