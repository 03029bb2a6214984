"""`swarmd`: the daemon's command line (`swarmd run --config FILE`).

The daemon's only command line is parsed with `argparse`, not typer: typer (with its click,
shellingham, uuid and subprocess) is 5 MB of RSS in every robot's process for two options
(`swarmctl bench bus` measures RSS; notes/h-mem-round4.md). Operators' tools keep typer.
The plain ``run --config FILE`` a unit runs is read without argparse (`plain_run`).
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

EXIT_CONFIG = 78
EXIT_USAGE = 2
LOG_LEVELS = ("debug", "info", "warning", "error")
CONFIG_OPTIONS = ("--config", "-c")
LOG_LEVEL_OPTION = "--log-level"


def plain_run(argv: Sequence[str]) -> tuple[Path, str] | None:
    """(config, log level) of the command line a robot's unit runs, ``run`` with
    ``--config FILE`` (or ``-c FILE``, ``--config=FILE``) and at most one ``--log-level
    LEVEL``, in any order; None for anything else (help, a mistake, an unusual form), which
    `parser` then reads. Where it answers, it answers as `parser` does.

    argparse (with gettext, locale, shutil, bz2 and lzma) costs 0.9 MB of RSS in every
    daemon for a command line that is the same at every start (notes/h-mem-round7.md).
    """
    if not argv or argv[0] != "run":
        return None
    values: dict[str, str] = {}
    rest = list(argv[1:])
    while rest:
        option = rest.pop(0)
        name, equals, value = option.partition("=")
        if not equals:
            if not rest:
                return None
            value = rest.pop(0)
        if name in CONFIG_OPTIONS and not (equals and name == "-c"):
            name = "config"
        elif name != LOG_LEVEL_OPTION:
            return None
        if name in values or not value or value.startswith("-"):
            return None
        values[name] = value
    level = values.get(LOG_LEVEL_OPTION, "info").lower()
    if "config" not in values or level not in LOG_LEVELS:
        return None
    return Path(values["config"]), level


def parser() -> argparse.ArgumentParser:
    """The full command line (help, usage errors); `plain_run` reads the common one."""
    import argparse

    root = argparse.ArgumentParser(
        prog="swarmd",
        description="The swarm daemon: one per robot.",
        allow_abbrev=False,
    )
    commands = root.add_subparsers(dest="command", metavar="COMMAND")
    run_cmd = commands.add_parser(
        "run",
        help="Run the daemon until SIGTERM or SIGINT.",
        description="Run the daemon until SIGTERM or SIGINT.",
        allow_abbrev=False,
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

    from swarmd.zenoh_runtime import trim_heap  # after prepare_process, as every import here

    # The imports and the daemon's start are done: what they freed goes back to the kernel.
    trim_heap()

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
    words = list(sys.argv[1:] if argv is None else argv)
    plain = plain_run(words)
    if plain is None:
        cli = parser()
        args = cli.parse_args(words)
        if args.command is None:
            cli.print_help(sys.stderr)
            raise SystemExit(EXIT_USAGE)
        plain = (args.config, args.log_level)
    if argv is None:
        # Started as a program (not called by a test): again under -OO, before the
        # daemon's imports (swarmd.startup_env).
        from swarmd.startup_env import restart_without_docstrings

        try:
            restart_without_docstrings()
        except OSError as error:
            # The docstrings only cost memory: a robot that cannot restart its
            # interpreter runs with them rather than not at all.
            print(f"swarmd: running with docstrings ({error})", file=sys.stderr)
    run(*plain)


if __name__ == "__main__":
    main()
