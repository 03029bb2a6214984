"""A daemon that joins its swarm without what it does not need at start (typer,
numpy.random, numpy.ma, numpy.polynomial, importlib.metadata's email and zipfile, Zenoh's
shared memory, docstrings), with its receive workers and malloc arenas as
`swarmd.zenoh_runtime` sets them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from fleet_support import Fleet, Observer

from swarmd import zenoh_runtime
from swarmd.cli import parser, plain_run

ROOT = Path(__file__).resolve().parents[2]
NOT_AT_START = (
    "typer",
    "click",
    "numpy.random",
    "numpy.ma",
    "numpy.polynomial",
    "email",
    "zipfile",
    "argparse",  # `swarmd run --config FILE` is read by swarmd.cli.plain_run
    "gettext",
    "shutil",
    "bz2",
    "lzma",
    "lz4",  # mcap.writer's, until an LZ4 chunk (swarmd.recorder.messages.DeferredLz4)
)
RX_THREADS = 5  # not the default, so the count shows the config reached Zenoh
ARENA_SIZE = 64 << 20  # glibc's HEAP_MAX_SIZE on 64-bit: a thread arena's reservation

# `swarmd run` as the robot runs it, telling on its way out which modules it had loaded.
WRAPPER = """
import os, sys
real_exit = os._exit
def exit_and_tell(code):
    with open(sys.argv[2], "w") as out:
        out.write("\\n".join(sorted(sys.modules)))
    real_exit(code)
os._exit = exit_and_tell
from swarmd.cli import main
main(["run", "--config", sys.argv[1]])
"""


def thread_arenas(pid: int) -> int:
    """glibc thread arenas in `pid`: anonymous reservations of 64 MiB, aligned to 64 MiB,
    whose used (rw) part is followed by the unused (---p) rest."""
    maps = []
    with open(f"/proc/{pid}/maps") as f:
        for line in f:
            parts = line.split()
            start, end = (int(x, 16) for x in parts[0].split("-"))
            maps.append((start, end, parts[1], len(parts) > 5))
    count = 0
    for (start, end, perm, named), after in zip(maps, [*maps[1:], None], strict=True):
        if named or not perm.startswith("rw") or start % ARENA_SIZE:
            continue
        whole = end - start
        if after is not None and after[0] == end and after[2] == "---p" and not after[3]:
            whole = after[1] - start
        count += whole == ARENA_SIZE
    return count


def mapped_libraries(pid: int) -> set[str]:
    """The files `pid` has mapped (libraries among them)."""
    with open(f"/proc/{pid}/maps") as f:
        return {parts[5] for parts in (line.split() for line in f) if len(parts) > 5}


def thread_names(pid: int) -> list[str]:
    names = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                names.append(f.read().strip())
        except FileNotFoundError:
            continue  # a thread that ended meanwhile
    return names


@pytest.mark.slow
def test_the_daemon_joins_without_the_modules_it_does_not_need(tmp_path: Path) -> None:
    fleet = Fleet(
        tmp_path,
        "t-imports",
        ["a1", "a2"],
        overrides={"a2": {"zenoh": {"rx_threads": RX_THREADS}}},
    )
    modules_file = tmp_path / "a2-modules.txt"
    env = {k: v for k, v in os.environ.items() if k not in ("ZENOH_RUNTIME", "MALLOC_ARENA_MAX")}
    fleet.start("a1")
    with (tmp_path / "a2.log").open("ab") as log:
        wrapped = subprocess.Popen(
            [sys.executable, "-c", WRAPPER, str(tmp_path / "a2.toml"), str(modules_file)],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    observer = Observer("t-imports", fleet.endpoints)
    try:
        observer.wait_for(
            lambda s: {"a1", "a2"} <= set(s) and "a1" in s["a2"].peers and "a2" in s["a1"].peers,
            90.0,
            "a1 and a2 to count each other",
        )
        names = thread_names(wrapped.pid)
        started = fleet.daemons["a1"].process
        assert started is not None
        with open(f"/proc/{started.pid}/cmdline", "rb") as f:
            a1_command = f.read().split(b"\0")
        arenas = thread_arenas(wrapped.pid)
        libraries = mapped_libraries(wrapped.pid)
        wrapped.send_signal(signal.SIGTERM)
        code = wrapped.wait(60)
    finally:
        observer.close()
        if wrapped.poll() is None:
            wrapped.kill()
            wrapped.wait()
        fleet.stop_all()
    assert code == 0, (tmp_path / "a2.log").read_text()[-3000:]
    # a1, started as a program (`python -m swarmd.cli run ...`), runs again under -OO in the
    # same process (swarmd.startup_env.restart_without_docstrings): no docstrings loaded.
    assert a1_command[1:5] == [b"-OO", b"-m", b"swarmd.cli", b"run"], a1_command
    modules = set(modules_file.read_text().split())
    assert {"zenoh", "numpy", "swarmd.daemon", "swarmd.bus"} <= modules
    loaded = sorted(m for m in modules if m.split(".")[0] in NOT_AT_START or m in NOT_AT_START)
    assert loaded == [], loaded
    # hashlib without OpenSSL (swarmd.startup_env): libcrypto is never mapped.
    assert not [lib for lib in libraries if "libcrypto" in lib], libraries
    # Zenoh's shared memory off (swarmd.bus): no peer's SHM segment is mapped.
    assert not [f for f in libraries if f.startswith("/dev/shm/")], libraries
    # RX_THREADS workers, and on demand a thread or two of the runtime's blocking pool
    # (named alike); never the default's sixteen.
    rx = sum(n.startswith("rx-") for n in names)
    assert RX_THREADS <= rx < zenoh_runtime.DEFAULT_RX_THREADS, names
    # The main arena is the brk heap; one more for every other thread at most.
    assert len(names) > 2 * zenoh_runtime.MALLOC_ARENAS
    assert arenas <= zenoh_runtime.MALLOC_ARENAS - 1, arenas


def parsed_by_argparse(words: list[str]) -> tuple[Path, str] | None:
    try:
        args = parser().parse_args(words)
    except SystemExit:
        return None
    return (args.config, args.log_level) if args.command == "run" else None


PLAIN_WORDS = [
    ["run", "--config", "r1.toml"],
    ["run", "-c", "/etc/swarmd/r1.toml"],
    ["run", "--config=r1.toml"],
    ["run", "--config", "r1.toml", "--log-level", "DEBUG"],
    ["run", "--log-level=warning", "-c", "a b.toml"],
    ["run", "--log-level", "error", "--config=x=y.toml"],
]
NOT_PLAIN_WORDS = [
    [],
    ["--help"],
    ["run"],
    ["run", "--help"],
    ["run", "-c"],
    ["run", "-c", "-x.toml"],
    ["run", "-c=r1.toml"],
    ["run", "-cr1.toml"],
    ["run", "--config="],
    ["run", "--conf", "r1.toml"],
    ["run", "-c", "a.toml", "-c", "b.toml"],
    ["run", "-c", "a.toml", "--log-level", "loud"],
    ["run", "--log-level", "info"],
    ["run", "-c", "a.toml", "extra"],
    ["run", "--", "-c", "a.toml"],
    ["start", "-c", "a.toml"],
]


@pytest.mark.parametrize("words", PLAIN_WORDS)
def test_the_plain_command_line_is_read_as_argparse_reads_it(words: list[str]) -> None:
    assert plain_run(words) is not None
    assert plain_run(words) == parsed_by_argparse(words)


@pytest.mark.parametrize("words", NOT_PLAIN_WORDS)
def test_anything_else_is_left_to_argparse(words: list[str]) -> None:
    assert plain_run(words) is None
