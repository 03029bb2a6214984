"""Real `swarmd` processes on one machine: configs, ports, start, kill -9, restart.

Used by `swarmctl sim --daemons`, the partition harness and the tests. Each daemon runs as
its own process (never forked from a process holding a Zenoh session: `subprocess` execs a
fresh interpreter), with its own config file, data directory and log file.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tools.sim.bytecode import bytecode_env, warm

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LISTEN_PORT_FLOOR = 10000
"""The least port `free_ports` hands out: above the well-known and registered services most
hosts run."""


def ephemeral_ports() -> tuple[int, int]:
    """The kernel's range for the local ports of outgoing connections (first, last), from
    `EPHEMERAL_RANGE_FILE`; Linux's default (32768, 60999) where it cannot be read."""
    try:
        first, last = (int(part) for part in EPHEMERAL_RANGE_FILE.read_text().split())
    except (OSError, ValueError):
        return 32768, 60999
    return first, last


def free_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """`count` distinct TCP ports that were free a moment ago on `host`, all below the
    kernel's ephemeral range.

    Why below it: a port the kernel picks for `bind(0)` comes from the range it also gives
    outgoing connections, so between this call and the daemon's own `bind` a peer's dial
    could take it (seen: `bench bus`, 8 daemons dialling each other, one listener refused
    with "Address already in use" for good, never linked). No connection is ever given a
    port outside the range, so a free one there stays free unless someone listens on it.

    Raises ValueError for a `count` below 0 or one the range below the ephemeral ports
    cannot hold; OSError if that many free ports cannot be found there.
    """
    first, _ = ephemeral_ports()
    ceiling = max(first, LISTEN_PORT_FLOOR + 1)
    span = ceiling - LISTEN_PORT_FLOOR
    if count < 0 or count > span // 2:
        raise ValueError(f"cannot pick {count} listen ports from {LISTEN_PORT_FLOOR}-{ceiling - 1}")
    rng = random.SystemRandom()
    ports: list[int] = []
    for _ in range(20 * count + 100):
        if len(ports) == count:
            return ports
        port = rng.randrange(LISTEN_PORT_FLOOR, ceiling)
        if port in ports:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            try:
                probe.bind((host, port))
            except OSError:
                continue
        ports.append(port)
    if len(ports) == count:
        return ports
    raise OSError(f"found {len(ports)} of {count} free ports on {host} below {ceiling}")


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str | Path):
        return json.dumps(str(value))
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table, e.g. inside an array ([[zones]])
        return "{" + ", ".join(f"{k} = {_toml_scalar(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A TOML document for nested dicts of scalars and lists (what our configs hold)."""
    lines = [
        f"{k} = {_toml_scalar(v)}"
        for k, v in data.items()
        if not isinstance(v, dict) and v is not None
    ]
    for key, value in data.items():
        if isinstance(value, dict):
            name = f"{prefix}{key}"
            body = dump_toml(value, prefix=f"{name}.")
            lines.append(f"\n[{name}]\n{body}" if body.strip() else f"\n[{name}]")
    return "\n".join(lines) + "\n"


def mesh_zenoh(
    port: int,
    peers: Sequence[int],
    host: str = "127.0.0.1",
    lease_ms: int = 1000,
    *,
    one_sided: bool = False,
) -> dict[str, Any]:
    """The [zenoh] table of a static loopback mesh: listen on one port, dial the others.

    `one_sided`: dial only the peers on higher ports, without gossip, so each pair has one
    link from the start. For a large fleet started at once (`bench bus`: with every daemon
    dialling every other and gossip on, 1 or 2 of 16 lowlatency daemons were left without
    links). Not for fleets that a CLI joins through one daemon: that needs gossip.
    """
    connect = [p for p in peers if p > port] if one_sided else list(peers)
    table: dict[str, Any] = {
        "listen": [f"tcp/{host}:{port}"],
        "connect": [f"tcp/{host}:{p}" for p in connect],
        "lease_ms": lease_ms,
    }
    if one_sided:
        table["gossip"] = False
    return table


@dataclass
class DaemonProcess:
    agent: str
    config: Path
    log_path: Path
    command_prefix: Sequence[str] = ()
    process: subprocess.Popen[bytes] | None = None
    exits: list[int] = field(default_factory=list)

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def start(self, extra_env: dict[str, str] | None = None) -> None:
        if self.running:
            raise RuntimeError(f"{self.agent} is already running")
        warm()  # compiled -OO modules, as a robot's venv has them (`tools.sim.bytecode`)
        # Later entries win: a caller's own PYTHONPYCACHEPREFIX overrides the fleet's cache.
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **bytecode_env(), **(extra_env or {})}
        with self.log_path.open("ab") as log_file:
            self.process = subprocess.Popen(
                [
                    *self.command_prefix,
                    sys.executable,
                    "-m",
                    "swarmd.cli",
                    "run",
                    "--config",
                    str(self.config),
                ],
                stdout=log_file,
                stderr=subprocess.STDOUT,
                env=env,
            )

    def kill(self) -> None:
        """SIGKILL: the power-cut case; nothing is flushed or undeclared."""
        if self.process is not None:
            if self.process.poll() is None:
                self.process.kill()
            self.exits.append(self.process.wait())
        self.process = None

    def pause(self) -> None:
        """SIGSTOP: the process gets no CPU at all (a starved robot's computer) until
        `resume`; its sockets stay open and its peers' leases run out."""
        if self.running:
            assert self.process is not None
            self.process.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        """SIGCONT after `pause` (harmless on a running process)."""
        if self.running:
            assert self.process is not None
            self.process.send_signal(signal.SIGCONT)

    def terminate(self, timeout: float = 5.0) -> int | None:
        """SIGTERM and wait; SIGKILL after `timeout`. Returns the exit code."""
        if self.process is None:
            return None
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGCONT)  # a paused process cannot take SIGTERM
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        code = self.process.returncode
        self.exits.append(code)
        self.process = None
        return code

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""
