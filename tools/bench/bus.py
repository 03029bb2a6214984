"""`swarmctl bench bus`: what the Zenoh bus costs and how fast it carries a real fleet's traffic.

Real `swarmd` processes on a static loopback mesh (`tools.sim.fleet`), watched by one observer
session in this process (`tools.ops.observe`), on one machine so that every wall clock is the
same clock. Three phases, each with a fresh fleet and fresh data directories:

1. Event propagation, `--daemons` daemons at `rate_hz` 10 (`state_publish_hz` = `rate_hz`, so
   every tick publishes its state): `--events` events are published one at a time, like
   `swarmctl event ee` does, each at a random phase of the daemons' ticks, each once the
   previous one reached everyone. Per event and daemon:
   (a) store: the first 1 ms poll that finds the event in the store's journal (the
       daemon's group commit: written and synced), minus the publish time;
   (b) phi: arrival here of the daemon's first state whose `phi_revision` and `events_known`
       show the event.
   An event counts as propagated when every daemon has it (the max over daemons). A daemon
   wakes between ticks for events and commands, so neither (a) nor (b) waits for a tick.
2. The same at each `--fast-rate-hz` (none by default; 0 skips). All daemons share
   this machine's cores, unlike robots: watch the phase's overrun share.
3. Load, `--load-daemons` daemons (default twice `--daemons`) at the default rates for
   `--seconds`: CPU % of one core from /proc/<pid>/stat, VmRSS, tick overruns from the
   agents' own states (the window's delta, and since start), c_k one-way latency
   (arrival here minus `CkUpdate.time`, the sender's wall clock when its tick began, so it
   includes that tick's control step), payload bytes per second per agent for c_k and state,
   and the bytes each daemon's TCP sockets sent (kernel counters via `ss`, when available).
   c_k latency is also reported for phase 1.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import json
import math
import os
import platform
import random
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import typer

from tools.bench.bus_blackhole import run_blackhole
from tools.bench.bus_fleet import CK_PUBLISH_HZ
from tools.bench.bus_phases import run_events, run_load
from tools.bench.bus_report import estimate_rate, notes, render, targets
from tools.bench.bus_sweep import parse_counts, render_sweep, run_sweep
from tools.errors import UserError

app = typer.Typer(help="Benchmarks of the Zenoh bus with real daemons.", no_args_is_help=True)


def run_bench(
    daemons: int,
    events: int,
    seconds: float,
    load_daemons: int,
    fast_rates_hz: Sequence[float],
    seed: int = 1,
    progress: bool = True,
    blackhole_events: int = 0,
) -> dict[str, Any]:
    rng = random.Random(seed)
    started = time.monotonic()

    def say(text: str) -> None:
        if progress:
            typer.echo(f"[bench bus {time.monotonic() - started:5.1f} s] {text}", err=True)

    root = Path(tempfile.mkdtemp(prefix="swarmd-bench-bus-"))
    report: dict[str, Any] = {
        "bench": "bus",
        "machine": {
            "cpus": os.cpu_count(),
            "kernel": platform.release(),
            "python": platform.python_version(),
            "zenoh": importlib.metadata.version("eclipse-zenoh"),
        },
        "settings": {
            "daemons": daemons,
            "events": events,
            "seconds": seconds,
            "load_daemons": load_daemons,
            "fast_rates_hz": list(fast_rates_hz),
            "blackhole_events": blackhole_events,
            "ck_publish_hz": CK_PUBLISH_HZ,
            "seed": seed,
        },
        "event_propagation": [],
        "blackhole": None,
        "load": None,
    }
    try:
        rates = [10.0, *(r for r in fast_rates_hz if r > 0 and r != 10.0)]
        for rate in rates:
            say(f"events: {daemons} daemons @ {rate:g} Hz, {events} events")
            report["event_propagation"].append(
                run_events(root / f"events-{rate:g}hz", daemons, events, rate, rng)
            )
        if blackhole_events > 0:
            say(f"black hole: {daemons} daemons, one frozen, {blackhole_events} events")
            report["blackhole"] = run_blackhole(
                root / "blackhole", max(3, daemons), blackhole_events, 10.0, rng
            )
        if seconds > 0 and load_daemons > 0:
            say(f"load: {load_daemons} daemons @ 10 Hz for {seconds:g} s")
            report["load"] = run_load(root / "load", load_daemons, seconds)
    except UserError as err:
        raise UserError(f"{err}\n(configs and daemon logs kept in {root})") from None
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    shutil.rmtree(root, ignore_errors=True)
    report["total_s"] = round(time.monotonic() - started, 1)
    report["estimated_rate_for_target_hz"] = estimate_rate(report["event_propagation"])
    report["targets"] = targets(report)
    report["pass"] = all(t["pass"] for t in report["targets"])
    report["notes"] = notes(report)
    return report


@app.callback()
def _group() -> None:
    """Benchmarks of the Zenoh bus with real daemons."""


@app.command("bus")
def bus(
    json_output: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    from_json: Annotated[
        Path | None, typer.Option(help="Render a report saved with --json; run nothing.")
    ] = None,
    daemons: Annotated[int, typer.Option(help="Daemons for the event phases.")] = 8,
    events: Annotated[int, typer.Option(help="Events per event phase.")] = 100,
    seconds: Annotated[float, typer.Option(help="Length of the load window, s (0 skips).")] = 25.0,
    load_daemons: Annotated[
        int | None, typer.Option(help="Daemons for the load phase (default: twice --daemons).")
    ] = None,
    fast_rate_hz: Annotated[
        list[float] | None,
        typer.Option(
            help="Loop rate of a further event phase (repeat; default 25 and 50; 0 skips)."
        ),
    ] = None,
    blackhole_events: Annotated[
        int,
        typer.Option(help="Events while one daemon is frozen (SIGSTOP), timed to the others."),
    ] = 20,
    sweep: Annotated[
        str | None,
        typer.Option(
            help="Only the cost sweep: a load window (--seconds) per fleet size, e.g. "
            "4,8,16,32: CPU, RSS, overruns, messages and bytes per daemon, and their slope."
        ),
    ] = None,
) -> None:
    """Event propagation, c_k latency, CPU/RSS/overruns and bytes/s with real daemons."""
    if sweep is not None:
        run_sweep_command(sweep, seconds, json_output)
        return
    if from_json is not None:
        typer.echo(render_saved(from_json, json_output))
        return
    if not 2 <= daemons <= 64:
        raise UserError(f"--daemons must be in [2, 64], got {daemons}")
    if events < 1:
        raise UserError(f"--events must be >= 1, got {events}")
    if not (math.isfinite(seconds) and seconds >= 0):
        raise UserError(f"--seconds must be >= 0, got {seconds}")
    load = 2 * daemons if load_daemons is None else load_daemons
    if not 0 <= load <= 64:
        raise UserError(f"--load-daemons must be in [0, 64], got {load}")
    fast_rates = [] if fast_rate_hz is None else fast_rate_hz
    for rate in fast_rates:
        if not (math.isfinite(rate) and 0 <= rate <= 100):
            raise UserError(f"--fast-rate-hz must be in [0, 100], got {rate}")
    if blackhole_events < 0:
        raise UserError(f"--blackhole-events must be >= 0, got {blackhole_events}")
    report = run_bench(
        daemons, events, seconds, load, fast_rates, blackhole_events=blackhole_events
    )
    typer.echo(json.dumps(report, indent=2) if json_output else render(report))


def render_saved(path: Path, json_output: bool) -> str:
    """A report saved with --json (the event and load phases, or a sweep), rendered again
    with its targets recomputed; no daemons run.

    Raises:
        UserError: the file cannot be read, is not JSON, or is not a bench bus report.
    """
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise UserError(f"cannot read a bench bus report from {path}: {err}") from None
    try:
        if not isinstance(saved, dict):
            raise TypeError("not a JSON object")
        if saved.get("bench") == "bus-sweep":
            return json.dumps(saved, indent=2) if json_output else render_sweep(saved)
        saved["targets"] = targets(saved)
        saved["pass"] = all(t["pass"] for t in saved["targets"])
        saved["notes"] = notes(saved)
        return json.dumps(saved, indent=2) if json_output else render(saved)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise UserError(f"{path} is not a bench bus report ({type(err).__name__}: {err})") from None


def run_sweep_command(text: str, seconds: float, json_output: bool) -> None:
    try:
        counts = parse_counts(text)
    except ValueError as err:
        raise UserError(str(err)) from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise UserError(f"--seconds must be > 0 for a sweep, got {seconds}")
    started = time.monotonic()

    def say(line: str) -> None:
        typer.echo(f"[bench bus {time.monotonic() - started:5.1f} s] {line}", err=True)

    root = Path(tempfile.mkdtemp(prefix="swarmd-bench-sweep-"))
    try:
        result = run_sweep(root, counts, seconds, say)
    except UserError as err:
        raise UserError(f"{err}\n(configs and daemon logs kept in {root})") from None
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    shutil.rmtree(root, ignore_errors=True)
    result["bench"] = "bus-sweep"
    result["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version()}
    typer.echo(json.dumps(result, indent=2) if json_output else render_sweep(result))


def main() -> None:
    try:
        app(prog_name="bench_bus")
    except UserError as err:
        print(f"bench_bus: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        main()
