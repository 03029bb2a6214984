"""The event and command store on disk: one file per item, replaced atomically.

Each event lives in `events/<id>.msg` and each operator's latest command in
`commands/<operator>.msg`, encoded with the wire codec (versioned, validated on load).
A write goes to a temporary file, is fsynced, and renamed over the old one, so a crash or a
full disk leaves either the old item or the new one, never a torn file. A file that fails
to decode at start (bit rot, a foreign file) is moved aside to `quarantine/` and counted,
never silently dropped and never fatal.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from protocol import codec
from protocol.models import Event, OperatorCommand

log = logging.getLogger("swarmd.store")


class StoreError(OSError):
    """The data directory cannot be used; the message says which path and why."""


@dataclass
class LoadReport:
    events: list[Event] = field(default_factory=list)
    commands: list[OperatorCommand] = field(default_factory=list)
    quarantined: list[str] = field(default_factory=list)


class Store:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.events_dir = root / "events"
        self.commands_dir = root / "commands"
        self.quarantine_dir = root / "quarantine"
        self.write_failures = 0
        self.last_error: str | None = None

    def open(self) -> None:
        """Create the folders and prove the directory is writable, or raise StoreError."""
        try:
            for folder in (self.root, self.events_dir, self.commands_dir):
                folder.mkdir(parents=True, exist_ok=True)
            probe = self.root / ".write-probe"
            with probe.open("wb") as f:
                f.write(b"ok")
                f.flush()
                os.fsync(f.fileno())
            probe.unlink()
        except OSError as err:
            raise StoreError(
                f"data directory {self.root} is not usable: {err.strerror or err}"
            ) from None
        for folder in (self.events_dir, self.commands_dir):
            for stale in folder.glob("*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()

    def load(self) -> LoadReport:
        report = LoadReport()
        for path in sorted(self.events_dir.glob("*.msg")):
            message = self._read(path, Event, report)
            if isinstance(message, Event):
                report.events.append(message)
        for path in sorted(self.commands_dir.glob("*.msg")):
            message = self._read(path, OperatorCommand, report)
            if isinstance(message, OperatorCommand):
                report.commands.append(message)
        return report

    def _read(
        self, path: Path, kind: type[Event] | type[OperatorCommand], report: LoadReport
    ) -> Event | OperatorCommand | None:
        try:
            return codec.decode(path.read_bytes(), kind)
        except (OSError, codec.DecodeError) as err:
            log.error("store: %s is unreadable (%s); moved to quarantine/", path.name, err)
            report.quarantined.append(path.name)
            with contextlib.suppress(OSError):
                self.quarantine_dir.mkdir(exist_ok=True)
                path.rename(self.quarantine_dir / path.name)
            return None

    def save_event(self, event: Event) -> bool:
        return self._write(self.events_dir / f"{event.id}.msg", codec.encode(event))

    def save_command(self, command: OperatorCommand) -> bool:
        return self._write(self.commands_dir / f"{command.operator}.msg", codec.encode(command))

    def _write(self, path: Path, data: bytes) -> bool:
        """Replace `path` atomically; False (logged, counted) when the disk refuses."""
        tmp = path.with_suffix(".tmp")
        try:
            with tmp.open("wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            dir_fd = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        except OSError as err:
            self.write_failures += 1
            self.last_error = f"cannot write {path}: {err.strerror or err}"
            log.error("store: %s", self.last_error)
            with contextlib.suppress(OSError):
                tmp.unlink()
            return False
        self.last_error = None
        return True
