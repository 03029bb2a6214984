"""`swarmctl`: the operator's and tester's command line.

A user mistake (bad coordinates, no swarm reachable, an unknown event id, a missing file)
ends with one line on stderr and a non-zero exit, never a traceback: commands raise
`UserError`, which `main` turns into that line and exit code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarmd.errors import SwarmdError
from tools.errors import UserError

app = typer.Typer(
    name="swarmctl",
    help="Drive, simulate and inspect a swarmd swarm.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command()
def sim(
    scenario: Annotated[str, typer.Argument(help="A built-in scenario name or a TOML file.")],
    agents: Annotated[int | None, typer.Option(help="Swarm size (benchmark targets).")] = None,
    duration: Annotated[float | None, typer.Option(help="Seconds to simulate.")] = None,
    dt: Annotated[float | None, typer.Option(help="Control period, s (default 0.1).")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed for starts and network loss.")] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder.")] = None,
    controller: Annotated[str | None, typer.Option(help="ergodic or smc.")] = None,
    daemons: Annotated[
        bool,
        typer.Option(
            "--daemons", help="One real swarmd process per agent, over Zenoh on loopback."
        ),
    ] = False,
    vehicle: Annotated[str, typer.Option(help="With --daemons: sim or mavlink.")] = "sim",
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
    stall: Annotated[
        list[str] | None,
        typer.Option(help="Starve controllers: AT:FOR[:AGENT] seconds (repeat; all agents)."),
    ] = None,
) -> None:
    """Run a scenario and write trajectories.csv, summary.json and the figures."""
    from tools.sim.scenario import ScenarioError, load_scenario, with_stalls

    try:
        spec = load_scenario(scenario)
    except ScenarioError as err:
        raise UserError(str(err)) from None
    update: dict[str, object] = {}
    if duration is not None:
        if duration <= 0:
            raise UserError(f"--duration must be > 0, got {duration}")
        update["duration"] = duration
    if dt is not None:
        if not 0 < dt <= 1:
            raise UserError(f"--dt must be in (0, 1] s, got {dt}")
        update["dt"] = dt
    if seed is not None:
        update["seed"] = seed
    if controller is not None:
        if controller not in ("ergodic", "smc"):
            raise UserError(f"--controller must be ergodic or smc, got {controller!r}")
        update["controller"] = controller
    if update:
        spec = spec.model_copy(update=update)
    if agents is not None:
        try:
            spec = spec.with_agents(agents)
        except ValueError as err:
            raise UserError(str(err)) from None
    if stall:
        try:
            spec = with_stalls(spec, stall)
        except ValueError as err:
            raise UserError(f"--stall: {err}") from None
    out_dir = out or Path("runs") / spec.name
    if figures:
        from tools.extras import require_plots

        require_plots("swarmctl sim's figures", instead="--no-figures")
    from tools.logs.outputs import write_outputs

    if daemons:
        from tools.sim.launcher import run_with_daemons

        if vehicle not in ("sim", "mavlink"):
            raise UserError(f"--vehicle must be sim or mavlink, got {vehicle!r}")
        record, extra = run_with_daemons(spec, out_dir, vehicle=vehicle)
    else:
        if vehicle != "sim":
            raise UserError("--vehicle mavlink needs --daemons")
        from tools.sim.inprocess import InProcessSwarm

        record = InProcessSwarm(spec).run()
        extra = {"mode": "in-process"}
    stalls = [[s.at, s.for_s, s.agent] for s in spec.timeline if s.do == "stall"]
    if stalls:
        extra["stalls"] = stalls
    summary = write_outputs(record, out_dir, figures=figures, extra=extra)
    typer.echo(
        f"{spec.name}: {len(record.roles)} agents, {spec.duration:g} s, "
        f"final swarm metric {summary['final_metric']:.3g}; wrote {out_dir}/"
    )


def _mount() -> None:
    from tools import mavsim
    from tools.bench import bus as bench_bus
    from tools.bench import controller as bench_controller
    from tools.bench import coverage as bench
    from tools.bench import figures as bench_figures
    from tools.bench import ground as bench_ground
    from tools.bench import hostile as bench_hostile
    from tools.bench import recorder as bench_recorder
    from tools.ops import keys, operate, zones

    bench.app.command("controller")(bench_controller.controller)
    bench.app.command("figures")(bench_figures.figures)
    bench.app.command("bus")(bench_bus.bus)
    bench.app.command("ground")(bench_ground.ground)
    bench.app.command("recorder")(bench_recorder.recorder)
    bench.app.command("hostile")(bench_hostile.hostile)
    app.add_typer(bench.app, name="bench", help="Benchmarks that print numbers.")
    app.add_typer(keys.app, name="keys", help="Make the swarm's CA and certificates.")
    app.add_typer(mavsim.app, name="mavsim", help="A MAVLink ArduRover simulator.")
    operate.register(app)
    zones.register(app)
    from tools.console import register as register_console
    from tools.logs import logplot, replay
    from tools.ops import foxglove as watch_foxglove
    from tools.partition import cli as partition

    app.add_typer(
        partition.app, name="partition", help="Partition real daemons in network namespaces."
    )
    register_console(app)
    app.command("replay")(replay.replay)
    app.command("recover")(replay.recover)
    app.command("plot")(logplot.plot)
    app.command("foxglove")(watch_foxglove.foxglove)


_mounted = False


def mounted_app() -> typer.Typer:
    """The `swarmctl` app with every command group mounted (for `main` and CliRunner)."""
    global _mounted
    if not _mounted:
        _mount()
        _mounted = True
    return app


def main(argv: list[str] | None = None) -> None:
    """Run `swarmctl`; always ends with SystemExit (0 on success)."""
    mounted_app()
    try:
        # Standalone mode: typer reports usage errors on stderr with exit code 2 itself.
        app(args=argv, prog_name="swarmctl")
    except SwarmdError as err:
        print(f"swarmctl: {err}".splitlines()[0], file=sys.stderr)
        raise SystemExit(err.exit_code) from None
    except OSError as err:
        # A file or folder the user named that cannot be read or written (--out, a log):
        # the user's environment, not a bug, so one line rather than a traceback.
        text = f"{err.filename}: {err.strerror}" if err.filename and err.strerror else str(err)
        print(f"swarmctl: {text}".splitlines()[0], file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
