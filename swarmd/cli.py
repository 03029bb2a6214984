"""`swarmd`: the daemon's command line (`swarmd run --config FILE`)."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

EXIT_CONFIG = 78

app = typer.Typer(
    name="swarmd",
    help="The swarm daemon: one per robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root() -> None:
    """The swarm daemon: one per robot."""


@app.command()
def run(
    config: Annotated[Path, typer.Option("--config", "-c", help="The robot's TOML config.")],
    log_level: Annotated[str, typer.Option(help="debug, info, warning or error.")] = "info",
) -> None:
    """Run the daemon until SIGTERM or SIGINT."""
    from swarmd.config import load_config
    from swarmd.errors import SwarmdError

    logging.basicConfig(
        level=getattr(logging, log_level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s"
        if os.environ.get("INVOCATION_ID") is None
        else "%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        daemon_config = load_config(config)
        from swarmd.daemon import Daemon

        daemon = Daemon(daemon_config)
    except SwarmdError as err:
        # A config, certificate or data folder that cannot work exits 78 (EX_CONFIG): the
        # unit's RestartPreventExitStatus, so systemd does not restart it in a loop.
        print(f"swarmd: {err}".splitlines()[0], file=sys.stderr)
        raise SystemExit(err.exit_code) from None
    daemon.install_signal_handlers()
    import zenoh

    try:
        code = daemon.run()
    except zenoh.ZError as err:
        # Only a config that Zenoh refuses gets here (a port in use or an address not up
        # yet is retried by the daemon): nothing a restart would fix without a config change.
        print(f"swarmd: zenoh: {str(err).splitlines()[0]}", file=sys.stderr)
        raise SystemExit(EXIT_CONFIG) from None
    # Everything is closed, stored and logged: skip the interpreter's teardown of every
    # event and of Zenoh's runtime, which took more than a second under load (SIGTERM must
    # end the daemon within 2 s).
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
