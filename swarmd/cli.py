"""`swarmd`: the daemon's command line (`swarmd run --config FILE`).

The daemon's only command line is parsed with `argparse`, not typer: typer (with its click,
shellingham, uuid and subprocess) is 5 MB of RSS in every robot's process for two options
(`swarmctl bench bus` measures RSS; notes/h-mem-round4.md). Operators' tools keep typer.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

EXIT_CONFIG = 78
EXIT_USAGE = 2
LOG_LEVELS = ("debug", "info", "warning", "error")


def terminal_columns(environ: Mapping[str, str] = os.environ) -> int:
    """The terminal's width as `shutil.get_terminal_size` tells it (``COLUMNS`` if a
    positive number, else the width of stdout's terminal, else 80), without importing
    shutil: with its bz2 and lzma it is 0.4 MB of RSS in every daemon, for the width of a
    help text argparse would format at every start (`marginal.py`, notes/h-mem-round7.md).
    """
    try:
        columns = int(environ.get("COLUMNS", "0"))
    except ValueError:
        columns = 0
    if columns > 0:
        return columns
    try:
        return os.get_terminal_size(sys.__stdout__.fileno()).columns or 80  # type: ignore[union-attr]
    except (AttributeError, ValueError, OSError):
        return 80


class HelpFormatter(argparse.HelpFormatter):
    """argparse's own formatter, as wide as the terminal (less 2, as argparse does), sized
    without shutil (`terminal_columns`)."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, width=terminal_columns() - 2)


def parser() -> argparse.ArgumentParser:
    root = argparse.ArgumentParser(
        prog="swarmd",
        description="The swarm daemon: one per robot.",
        allow_abbrev=False,
        formatter_class=HelpFormatter,
    )
    commands = root.add_subparsers(dest="command", metavar="COMMAND")
    run_cmd = commands.add_parser(
        "run",
        help="Run the daemon until SIGTERM or SIGINT.",
        description="Run the daemon until SIGTERM or SIGINT.",
        allow_abbrev=False,
        formatter_class=HelpFormatter,
    )
    run_cmd.add_argument(
        "--config", "-c", type=Path, required=True, help="The robot's TOML config."
    )
    run_cmd.add_argument(
        "--log-level",
        default="info",
        type=str.lower,
        choices=LOG_LEVELS,
        help="debug, info, warning or error (default: info).",
    )
    return root


def run(config: Path, log_level: str = "info") -> None:
    """Run the daemon until SIGTERM or SIGINT; exits the process with the daemon's code."""
    from swarmd.startup_env import prepare_process

    settled = prepare_process()  # before numpy, pydantic and hashlib are imported
    from swarmd.config import load_config
    from swarmd.errors import SwarmdError

    logging.basicConfig(
        level=getattr(logging, log_level.upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s"
        if os.environ.get("INVOCATION_ID") is None
        else "%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    logging.getLogger("swarmd").debug("process: %s", ", ".join(settled) or "as given")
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


def main(argv: Sequence[str] | None = None) -> None:
    """`swarmd COMMAND ...`; without a command, the help (exit 2, as a usage error)."""
    cli = parser()
    args = cli.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.command is None:
        cli.print_help(sys.stderr)
        raise SystemExit(EXIT_USAGE)
    if argv is None:
        # Started as a program (not called by a test): again under -OO, before the
        # daemon's imports (swarmd.startup_env).
        from swarmd.startup_env import restart_without_docstrings

        restart_without_docstrings()
    run(args.config, args.log_level)


if __name__ == "__main__":
    main()
