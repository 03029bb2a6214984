"""`swarmctl partition`: run fault scenarios against real daemons in network namespaces."""

from __future__ import annotations

import json
import shutil
import signal
import tempfile
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated, Any

import typer

from tools.errors import UserError

if TYPE_CHECKING:
    from tools.partition.scenario import Scenario

app = typer.Typer(
    help="Partition real daemons in network namespaces and report what held.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    # SIGTERM takes the same path as Ctrl-C, so `finally` tears the namespaces down.
    raise KeyboardInterrupt


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="A built-in scenario name or a TOML file.")],
    agents: Annotated[int | None, typer.Option(help="Number of daemons (a1..aN).")] = None,
    step: Annotated[
        list[str] | None,
        typer.Option("--step", help="An extra timeline step, e.g. '3 split a1,a2/a3,a4' (repeat)."),
    ] = None,
    duration: Annotated[float | None, typer.Option(help="Seconds of timeline.")] = None,
    report: Annotated[Path | None, typer.Option(help="Write the full report as JSON here.")] = None,
    workdir: Annotated[Path | None, typer.Option(help="Configs, logs and stores go here.")] = None,
    keep: Annotated[bool, typer.Option(help="Keep the workdir even when the run passed.")] = False,
    repeat: Annotated[
        int, typer.Option(min=1, max=100, help="Play it this many times; print each and a summary.")
    ] = 1,
) -> None:
    """Start the daemons, play the timeline, print detection/convergence times and losses."""
    from tools.partition.scenario import ScenarioError, load_scenario, parse_step

    try:
        spec = load_scenario(scenario)
        if agents is not None:
            spec = spec.with_agents(agents)
        extra = [parse_step(text) for text in step or []]
        if extra or duration is not None:
            spec = spec.with_steps(extra, duration)
    except ScenarioError as err:
        raise UserError(str(err)) from None
    results: list[dict[str, object]] = []
    failed = 0
    for index in range(repeat):
        if repeat > 1:
            typer.echo(f"--- run {index + 1} of {repeat}")
        folder = workdir / f"run-{index + 1}" if workdir is not None and repeat > 1 else workdir
        result, problems = _play_once(spec, folder, keep, report if repeat == 1 else None)
        failed += bool(problems)
        if result is not None:
            results.append(result)
    if repeat > 1:
        from tools.partition.report import format_repeats

        typer.echo(format_repeats(results, failed, repeat))
        if report is not None:
            report.write_text(json.dumps(results, indent=1, default=str))
    if failed:
        raise typer.Exit(1)


def _play_once(
    spec: Scenario, workdir: Path | None, keep: bool, report: Path | None
) -> tuple[dict[str, Any] | None, list[str]]:
    from tools.partition.harness import Harness, HarnessError
    from tools.partition.report import analyze, failures, format_report

    root = workdir or Path(tempfile.mkdtemp(prefix="swarmd-partition-"))
    # Also SIGINT: a shell that started us in the background may have set it to be ignored.
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGTERM, signal.SIGINT)}
    harness = Harness(spec, root, echo=typer.echo)
    problems: list[str] = []
    result: dict[str, Any] | None = None
    try:
        harness.start()
        harness.run()
        result = analyze(harness)
        problems = failures(result)
        typer.echo(format_report(result))
        if report is not None:
            report.write_text(json.dumps(result, indent=1, default=str))
    except HarnessError as err:
        problems = [str(err)]
        raise UserError(str(err)) from None
    except KeyboardInterrupt:
        problems = ["interrupted"]
        typer.echo("interrupted: tearing down", err=True)
        raise typer.Exit(130) from None
    finally:
        harness.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if problems or keep:
            typer.echo(f"logs, configs and stores kept in {root}")
        elif workdir is None:
            shutil.rmtree(root, ignore_errors=True)
    return result, problems


@app.command()
def probe(
    agents: Annotated[
        int, typer.Option(min=4, max=32, help="Zenoh sessions, split in halves.")
    ] = 4,
    repeat: Annotated[int, typer.Option(min=1, max=100, help="Runs per runtime setting.")] = 3,
    rx_threads: Annotated[
        list[int] | None,
        typer.Option(
            "--rx-threads",
            help="Receive workers to compare (0 = Zenoh's own runtime); default 0 and 16.",
        ),
    ] = None,
) -> None:
    """Pure Zenoh, no daemon: how long a split silences the links that stay up."""
    from tools.partition.netns import NetnsError, missing_requirements
    from tools.partition.zenoh_probe import format_probe, probe_once

    problem = missing_requirements()
    if problem is not None:
        raise UserError(problem)
    settings = rx_threads or [0, 16]
    for threads in settings:
        label = "Zenoh's own runtime" if threads == 0 else f"{threads} receive workers"
        worst: list[float] = []
        for index in range(repeat):
            try:
                result = probe_once(agents, threads)
            except (NetnsError, RuntimeError) as err:
                raise UserError(str(err)) from None
            worst.append(max(result["same_side_silence_s"].values(), default=0.0))
            typer.echo(f"{label}, run {index + 1} of {repeat}, {agents} sessions:")
            typer.echo(format_probe(result))
        typer.echo(
            f"{label}: worst same-side silence per run "
            + " ".join(f"{w:.2f}" for w in worst)
            + " s"
        )


@app.command()
def check() -> None:
    """Say whether this machine can run the harness (root, iproute2, packet filter, netem)."""
    from tools.partition.netns import firewall_tool, missing_requirements

    problem = missing_requirements()
    if problem is not None:
        raise UserError(problem)
    typer.echo(
        f"ok: root, iproute2, network namespaces, packet filter {firewall_tool()}; "
        f"tc {'found' if shutil.which('tc') else 'missing (no loss/delay/jitter)'}"
    )


@app.command()
def cleanup(
    all_runs: Annotated[
        bool,
        typer.Option("--all", help="Also remove namespaces of runs whose process is still alive."),
    ] = False,
) -> None:
    """Delete namespaces (and kill their processes) left behind by crashed runs."""
    from tools.partition.netns import cleanup_leftovers, missing_requirements

    problem = missing_requirements()
    if problem is not None:
        raise UserError(problem)
    removed = cleanup_leftovers(include_live=all_runs)
    typer.echo(
        f"removed {len(removed)} namespaces" + (f": {', '.join(removed)}" if removed else "")
    )


@app.command("list")
def list_scenarios() -> None:
    """The built-in scenarios."""
    from tools.partition.scenario import builtin_names, load_scenario

    for name in builtin_names():
        spec = load_scenario(name)
        steps = ", ".join(s.describe() for s in spec.timeline)
        typer.echo(f"{name:<18} {spec.agents} agents, {spec.duration:g} s: {steps}")


def main() -> None:
    import sys

    try:
        app()
    except UserError as err:
        print(f"swarmctl partition: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
