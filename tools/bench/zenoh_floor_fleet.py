"""The member processes of `tools.bench.zenoh_floor`: started, talked to, always stopped.

Each member (`tools.bench.zenoh_floor_member`) listens on a loopback port of its own and
dials only the members on higher ports (each pair linked once, no gossip: the bench fleet's
`one_sided` mesh). The fleet talks to them over their stdin and stdout, one JSON object a
line; their stderr goes to a file shown when one exits early. Leaving the `with` block ends
them all: stdin closed (a member exits at its end), then SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

from tools.errors import UserError
from tools.sim.bytecode import bytecode_env, warm
from tools.sim.fleet import free_ports

HOST = "127.0.0.1"
STOP_WAIT_S = 5.0
"""How long members get to close their sessions once stdin ends, then SIGTERM as long."""
MARK_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class MemberSpec:
    """One member: its agent id, near cell, and the member's other arguments."""

    agent: str
    cell: tuple[int, int]
    args: list[str] = field(default_factory=list)


@dataclass
class Member:
    spec: MemberSpec
    process: subprocess.Popen[bytes]
    stderr_path: Path
    buffer: bytes = b""
    linked: bool = False

    def lines(self, data: bytes) -> list[dict[str, Any]]:
        """The complete JSON lines in what was buffered plus `data`."""
        self.buffer += data
        *complete, self.buffer = self.buffer.split(b"\n")
        return [json.loads(line) for line in complete if line.strip()]


class Fleet:
    """Members of swarm `swarm`, one per spec, started on `__enter__`, stopped on exit."""

    def __init__(self, swarm: str, specs: list[MemberSpec]) -> None:
        if len(specs) < 2:
            raise ValueError(f"a fleet needs at least 2 members, got {len(specs)}")
        self.swarm = swarm
        self.specs = specs
        self.members: list[Member] = []
        self.endpoints: list[str] = []
        """The members' listen endpoints (known once started)."""
        self._dir = tempfile.TemporaryDirectory(prefix="zenoh-floor-")

    def __enter__(self) -> Fleet:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> None:
        ports = free_ports(len(self.specs), HOST)
        self.endpoints = [f"tcp/{HOST}:{p}" for p in ports]
        peers = len(self.specs) - 1
        for spec, port in zip(self.specs, ports, strict=True):
            connect = ",".join(f"tcp/{HOST}:{p}" for p in ports if p > port)
            command = [
                sys.executable,
                "-OO",  # as `swarmd run` restarts itself (`swarmd.startup_env`)
                "-m",
                "tools.bench.zenoh_floor_member",
                f"--swarm={self.swarm}",
                f"--agent={spec.agent}",
                f"--listen=tcp/{HOST}:{port}",
                f"--connect={connect}",
                f"--peers={peers}",
                f"--cell={spec.cell[0]},{spec.cell[1]}",
                *spec.args,
            ]
            stderr_path = Path(self._dir.name) / f"{spec.agent}.err"
            with stderr_path.open("wb") as stderr:
                process = subprocess.Popen(
                    command,
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=stderr,
                    start_new_session=True,  # Ctrl-C reaches the parent, which stops them
                    env=self._environment(),
                )
            self.members.append(Member(spec, process, stderr_path))

    @staticmethod
    def _environment() -> dict[str, str]:
        # The members import the same tree as this process (tools/ and swarmd/), compiled
        # as the daemons' (`tools.sim.bytecode`).
        warm()
        env = dict(os.environ, **bytecode_env())
        root = str(Path(__file__).resolve().parents[2])
        path = env.get("PYTHONPATH")
        env["PYTHONPATH"] = root if not path else f"{root}{os.pathsep}{path}"
        return env

    def pids(self) -> list[int]:
        return [m.process.pid for m in self.members]

    @staticmethod
    def clock() -> float:
        return time.monotonic()

    def check_running(self) -> None:
        """UserError with the end of its stderr if a member has exited."""
        for member in self.members:
            code = member.process.poll()
            if code is not None:
                tail = member.stderr_path.read_text(errors="replace")[-1500:]
                raise UserError(
                    f"member {member.spec.agent} exited (code {code}); its stderr ends:\n{tail}"
                )

    def _read(self, timeout: float) -> list[tuple[Member, dict[str, Any]]]:
        """The JSON lines members printed within `timeout` s (at least one, or none)."""
        streams = {m.process.stdout.fileno(): m for m in self.members if m.process.stdout}
        ready, _, _ = select.select(list(streams), [], [], timeout)
        out = []
        for fd in ready:
            member = streams[fd]
            data = os.read(fd, 65536)
            if not data:
                self.check_running()
                continue
            out += [(member, line) for line in member.lines(data)]
        return out

    def wait_linked(self, timeout: float) -> float:
        """Until every member heard all the others; returns seconds.

        Raises:
            UserError: not within `timeout` s, or a member exited.
        """
        start = time.monotonic()
        while not all(m.linked for m in self.members):
            left = start + timeout - time.monotonic()
            if left <= 0:
                late = [m.spec.agent for m in self.members if not m.linked]
                raise UserError(
                    f"{len(late)} of {len(self.members)} members did not hear all the others "
                    f"within {timeout:.0f} s: {', '.join(late)}"
                )
            for member, line in self._read(min(left, 0.5)):
                if line.get("linked"):
                    member.linked = True
            self.check_running()
        return time.monotonic() - start

    def settle(self, seconds: float, idle: Callable[[], object] | None = None) -> None:
        """Wait `seconds`, checking that every member still runs (and calling `idle` every
        0.1 s, if given)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(left, 0.1))
            if idle is not None:
                idle()
            self.check_running()

    def mark(self) -> list[dict[str, int]]:
        """Every member's counters now, in member order, with ``received`` their sum."""
        for member in self.members:
            assert member.process.stdin is not None
            member.process.stdin.write(b"mark\n")
            member.process.stdin.flush()
        marks: dict[int, dict[str, int]] = {}
        end = time.monotonic() + MARK_TIMEOUT_S
        while len(marks) < len(self.members):
            if time.monotonic() > end:
                raise UserError(f"{len(self.members) - len(marks)} members did not answer")
            for member, line in self._read(0.5):
                if "mark" in line:
                    counts = {k: int(v) for k, v in line["mark"].items()}
                    counts["received"] = sum(
                        v for k, v in counts.items() if k in ("ck", "state", "alive", "other")
                    )
                    marks[id(member)] = counts
        return [marks[id(m)] for m in self.members]

    def stop(self) -> None:
        """End every member: stdin closed, SIGTERM after `STOP_WAIT_S`, SIGKILL after
        another; waits for each (none is left behind)."""
        for member in self.members:
            if member.process.stdin is not None:
                with contextlib.suppress(OSError):  # a member gone already
                    member.process.stdin.close()
        for sig in (None, signal.SIGTERM, signal.SIGKILL):
            if sig is not None:
                for member in self.members:
                    if member.process.poll() is None:
                        member.process.send_signal(sig)
            end = time.monotonic() + STOP_WAIT_S
            while time.monotonic() < end and any(m.process.poll() is None for m in self.members):
                time.sleep(0.02)
        for member in self.members:
            member.process.wait()
            if member.process.stdout is not None:
                member.process.stdout.close()
        self._dir.cleanup()


__all__ = ["Fleet", "MemberSpec"]
