"""`swarmctl bench hostile`: real daemons on loopback against hostile inputs, with numbers.

Three classes, each with a fresh fleet of `--daemons` `swarmd` processes of an unsigned
swarm on plain TCP (`tools.bench.hostile_fleet`), 10 Hz loops, state at 10 Hz, anti-entropy
every 2 s:

1. poison (`tools.bench.hostile_classes.run_poison`): events past every bound, the clear
   of a valid pair, a hostile queryable answering every resync with poison, a restart.
2. impostor (`run_impostor`): c_k under another agent's id, on the receiver's own key,
   from 300 new ids, and a fake liveliness token.
3. flood (`tools.bench.hostile_flood.run_flood`): `--events` distinct valid DD events in
   `--seconds` from one robot-like origin that serves what it sent; then SIGTERM to every
   daemon under a second flood.

For each: inputs sent, the loop's tick rate meanwhile (per daemon, from its states: ticks
over the window), counted rejections, what is missing from a daemon's store on disk once
stopped (lost, must be 0), and for the flood the state rate, the longest gap between two
states, the time until every daemon held every event, and the time to exit on SIGTERM.
The machine's load average is printed with each. Forged commands and control under TLS +
ACL and a full disk are not run here (their tests are named at the end).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Annotated, Any

import typer

from tools.bench.hostile_classes import run_impostor, run_poison
from tools.bench.hostile_fleet import HostileFleet, machine_load
from tools.bench.hostile_flood import run_flood
from tools.errors import UserError

ELSEWHERE = {
    "forged command and control (robot certificate, TLS + ACL)": (
        "tests/swarmd/test_daemon_tls.py"
    ),
    "disk full, then freed": "tests/swarmd/test_disk_faults.py",
}


def _per_daemon(values: dict[str, Any], unit: str = "", digits: int = 1) -> str:
    if not values:
        return "-"
    parts = []
    for agent, value in sorted(values.items()):
        text = (
            "none"
            if value is None
            else f"{value:.{digits}f}{unit}"
            if isinstance(value, float)
            else f"{value}{unit}"
        )
        parts.append(f"{agent} {text}")
    return ", ".join(parts)


def render(report: dict[str, Any]) -> str:
    lines = [f"bench hostile: {report['daemons']} daemons, {report['machine']}"]
    poison = report.get("poison")
    if poison:
        lines += [
            "",
            "poison events (bounds, the fatal clear, a hostile resync answer, a restart)",
            f"  inputs sent        {poison['inputs']}",
            f"  loop rate          {_per_daemon(poison['tick_hz'], ' Hz')}",
            f"  rejected (counted) {_per_daemon(poison['rejected'])}",
            f"  lost               {_per_daemon(poison['lost'])}",
            f"  stored wrongly     {_per_daemon(poison['stored_wrongly'])}",
            f"  alive              {_per_daemon(poison['alive'])}",
            f"  {poison['load']}",
        ]
    impostor = report.get("impostor")
    if impostor:
        lines += [
            "",
            "impostor c_k and a fake liveliness token (plain TCP)",
            f"  inputs sent        {impostor['inputs']}",
            f"  loop rate          {_per_daemon(impostor['tick_hz'], ' Hz')}",
            f"  rejected (counted) {_per_daemon(impostor['rejected'])}",
            f"  real agent counted {impostor['real_agent_counted']}",
            f"  fake peer counted  {impostor['fake_peer_counted']}",
            f"  metric             {_per_daemon(impostor['metric'], digits=3)}",
            f"  lost               {impostor['lost']}",
            f"  alive              {_per_daemon(impostor['alive'])}",
            f"  {impostor['load']}",
        ]
    flood = report.get("flood")
    if flood:
        lines += [
            "",
            f"valid flood: {flood['events']} distinct DD events in {flood['send_s']:.2f} s",
            f"  loop rate          {_per_daemon(flood['tick_hz'], ' Hz')} (configured 10 Hz)",
            f"  states published   {_per_daemon(flood['state_hz'], ' /s')} (configured 10 /s)",
            f"  longest state gap  {_per_daemon(flood['max_state_gap_s'], ' s', 2)}",
            f"  overruns           {_per_daemon(flood['overruns'])}",
            f"  rejected (counted) {_per_daemon(flood['rejected_during'])} during the flood",
            "  all stored after   "
            + (
                "not within the timeout"
                if flood["converge_s"] is None
                else f"{flood['converge_s']:.1f} s from the first event"
            ),
            f"  stored             {_per_daemon(flood['stored'])}",
            f"  lost               {_per_daemon(flood['lost'])}",
            f"  alive after flood  {_per_daemon(flood['alive_after_flood'])}",
            f"  SIGTERM to exit    {_per_daemon(flood['sigterm_s'], ' s', 2)} "
            f"(under a flood of {flood['sigterm_flood_events']} more events)",
            "  totals at exit     "
            + "; ".join(
                f"{a}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items()))
                for a, c in sorted(flood["counts"].items())
            ),
            f"  before: {flood['load_before']}",
            f"  after:  {flood['load_after']}",
        ]
    lines += ["", "not run here:"]
    lines += [f"  {what}: {where}" for what, where in ELSEWHERE.items()]
    return "\n".join(lines)


def run_bench(
    daemons: int,
    events: int,
    seconds: float,
    converge_timeout: float,
    classes: list[str],
    say: Any = print,
) -> dict[str, Any]:
    root = Path(tempfile.mkdtemp(prefix="swarmctl-bench-hostile-"))
    report: dict[str, Any] = {"daemons": daemons, "machine": machine_load()}
    try:
        if "poison" in classes:
            report["poison"] = run_poison(HostileFleet(root / "poison", daemons), say)
        if "impostor" in classes:
            report["impostor"] = run_impostor(HostileFleet(root / "impostor", daemons), say)
        if "flood" in classes:
            fleet = HostileFleet(root / "flood", daemons)
            report["flood"] = run_flood(fleet, events, seconds, converge_timeout, say).as_dict()
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return report


CLASSES = ("poison", "impostor", "flood")


def hostile(
    json_output: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    daemons: Annotated[int, typer.Option(help="Daemons in each fleet.")] = 2,
    events: Annotated[int, typer.Option(help="Distinct valid events in the flood.")] = 26_000,
    seconds: Annotated[float, typer.Option(help="Seconds to send the flood in.")] = 5.0,
    converge_timeout: Annotated[
        float, typer.Option(help="Seconds to wait for every daemon to store every event.")
    ] = 600.0,
    only: Annotated[
        list[str] | None, typer.Option(help=f"Run only this class (repeat): {', '.join(CLASSES)}.")
    ] = None,
) -> None:
    """Hostile inputs against real daemons: loop rate, rejections, losses, SIGTERM time."""
    if not 2 <= daemons <= 8:
        raise UserError(f"--daemons must be in [2, 8], got {daemons}")
    if not 1 <= events <= 200_000:
        raise UserError(f"--events must be in [1, 200000], got {events}")
    if not 0.1 <= seconds <= 600:
        raise UserError(f"--seconds must be in [0.1, 600], got {seconds}")
    classes = list(only) if only else list(CLASSES)
    unknown = sorted(set(classes) - set(CLASSES))
    if unknown:
        raise UserError(f"--only must be one of {', '.join(CLASSES)}, got {unknown[0]}")

    def say(text: str) -> None:
        typer.echo(text, err=True)

    report = run_bench(daemons, events, seconds, converge_timeout, classes, say)
    typer.echo(json.dumps(report, indent=2) if json_output else render(report))
