"""The daemon's shell around its core (record, feed, record), for tests that record an
in-process sim (`InProcessSwarm.cores[agent] = RecordingShell(core, recorder)`)."""

from __future__ import annotations

from typing import Any

from swarmd.core import AgentCore
from swarmd.effects import Effect
from swarmd.inputs import CoreInput
from swarmd.recorder import Recorder


class RecordingShell:
    """What the daemon does around its core (record, feed, record), for the in-process sim."""

    def __init__(self, core: AgentCore, recorder: Recorder) -> None:
        self.core = core
        self.recorder = recorder

    def feed(self, item: CoreInput) -> list[Effect]:
        self.recorder.record_input(item)
        effects = self.core.feed(item)
        self.recorder.record_result(item, effects)
        return effects

    def __getattr__(self, name: str) -> Any:
        return getattr(self.core, name)
