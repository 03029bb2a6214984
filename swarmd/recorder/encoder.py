"""Turns the daemon's recorder calls into (topic, JSON) messages; the MCAP writer and the
live view say where the messages go."""

from __future__ import annotations

import json
import logging
import time

import msgpack

from swarmd.core import AgentCore
from swarmd.effects import Effect
from swarmd.inputs import CoreInput, Received, Tick
from swarmd.recorder.format import TOPIC_PHI, TOPIC_REJECTION, TOPIC_TIMING
from swarmd.recorder.inputs import (
    TOPIC_RECEIVED,
    encode_input,
    encode_received,
    encode_result,
    input_topic,
    rejected_only,
    result_topic,
    tick_facts,
)
from swarmd.recorder.location import TOPIC_LOCATION, location_fix
from swarmd.recorder.records import Record, Rejection, phi_record, timing_json

log = logging.getLogger("swarmd.recorder")

REJECTIONS_PER_SECOND = 5


class RecordEncoder:
    """The Recorder interface over `emit`.

    Subclasses say where messages go (`emit`), whether a topic is wanted at all (so nothing
    is serialised for nobody), and what to do after each result (flush, rotate). The
    recorder runs on the daemon's loop thread and never stops the robot: any error while
    recording is logged once and recording stops.
    """

    def __init__(self, core: AgentCore) -> None:
        self.core = core
        self.failed: str | None = None
        self.seq = 0
        """The sequence number the next input gets."""
        self._feed_started = 0.0
        self._record_s = 0.0
        self._rejections: dict[str, tuple[int, int, int]] = {}
        self._input_rejections: dict[str, tuple[int, int, int]] = {}
        self._pending: tuple[int, CoreInput] | None = None
        self._packer = msgpack.Packer(use_bin_type=True)
        """This recorder's own (a Packer is not shared between threads)."""

    # -- what subclasses provide ------------------------------------------------------------

    @property
    def active(self) -> bool:
        return self.failed is None

    def wants(self, topic: str) -> bool:
        return True

    def emit(self, topic: str, data: bytes, seq: int) -> None:
        raise NotImplementedError

    def emit_received(self, seq: int, item: Received) -> None:
        """`emit` of input `seq`, a Received, as `encode_input` writes it (a subclass may
        encode it later, with others)."""
        self.emit(TOPIC_RECEIVED, encode_received(seq, item, self._packer), seq)

    def after_result(self) -> None:
        pass

    def stop(self) -> None:
        pass

    # -- the Recorder interface ---------------------------------------------------------------

    def record_input(self, item: CoreInput) -> None:
        if not self.active:
            return
        # Written with its result: an input the core only rejected changed nothing, so under
        # a flood a few per reason and second are kept (replay reproduces those; the others
        # leave a counted gap in the sequence), and recording stays bounded per tick.
        self._pending = (self.seq, item)
        self.seq += 1
        self._feed_started = time.perf_counter()

    def record_result(self, item: CoreInput, effects: list[Effect]) -> None:
        if not self.active:
            return
        start = time.perf_counter()
        feed_s = start - self._feed_started
        seq = self.seq - 1
        pending, self._pending = self._pending, None
        if not effects and type(item) is Received and pending is not None and pending[1] is item:
            # The common case, most of a tick's calls: a peer's message that returned nothing
            # writes its input only (the same bytes as below, fewer steps).
            try:
                if self.wants(TOPIC_RECEIVED):
                    self.emit_received(seq, item)
                self.after_result()
            except Exception as err:
                self.fail(err)
            self._record_s += time.perf_counter() - start
            return
        try:
            if pending is not None and pending[1] is item:
                reason = rejected_only(item, effects)
                if reason is not None and not self._allow(self._input_rejections, reason):
                    self._record_s += time.perf_counter() - start
                    return
                topic = input_topic(item)
                if self.wants(topic):
                    self.emit(topic, encode_input(seq, item), seq)
            output = self.core.last_output if isinstance(item, Tick) else None
            result_to = result_topic(item, effects)
            if result_to is not None and self.wants(result_to):
                self.emit(result_to, encode_result(seq, item, effects, output), seq)
            facts = tick_facts(item, output)
            if facts is not None:
                if facts.phi_changed and self.wants(TOPIC_PHI):
                    self.write(TOPIC_PHI, phi_record(seq, self.core), seq)
                if self.wants(TOPIC_LOCATION):
                    fix = location_fix(
                        facts.lat,
                        facts.lon,
                        facts.heading,
                        facts.wall_time,
                        self.core.settings.agent,
                    )
                    if fix is not None:
                        self.emit(TOPIC_LOCATION, json.dumps(fix).encode(), seq)
                self._record_s += time.perf_counter() - start
                if self.wants(TOPIC_TIMING):
                    timing = timing_json(seq, feed_s * 1e6, self._record_s * 1e6)  # a `Timing`
                    self.emit(TOPIC_TIMING, timing, seq)
                # A flush (and a rotation) counts toward the next tick's record_us.
                self._record_s = 0.0
                start = time.perf_counter()
            self.after_result()
        except Exception as err:
            self.fail(err)
        self._record_s += time.perf_counter() - start

    def record_rejection(self, reason: str, detail: str) -> None:
        if not self.active or not self.wants(TOPIC_REJECTION):
            return
        start = time.perf_counter()
        # Rejections are not core inputs, and a flood of garbage must not become a flood of
        # log writes: a few per reason and second, with a count of those left out.
        suppressed = self._rejections.get(reason, (0, 0, 0))[2]
        if not self._allow(self._rejections, reason):
            self._record_s += time.perf_counter() - start
            return
        try:
            record = Rejection(
                seq=self.seq - 1, reason=reason, detail=detail[:500], suppressed=suppressed
            )
            self.write(TOPIC_REJECTION, record, self.seq - 1)
        except Exception as err:
            self.fail(err)
        self._record_s += time.perf_counter() - start

    def close(self) -> None:
        if not self.active:
            return
        try:
            self.stop()
        except Exception as err:
            self.fail(err)

    # -- helpers --------------------------------------------------------------------------------

    @staticmethod
    def _allow(windows: dict[str, tuple[int, int, int]], reason: str) -> bool:
        """A few per reason and wall-clock second; counts what it refuses."""
        second = int(time.monotonic())
        window, written, suppressed = windows.get(reason, (second, 0, 0))
        if window != second:
            window, written = second, 0
        if written >= REJECTIONS_PER_SECOND:
            windows[reason] = (window, written, suppressed + 1)
            return False
        windows[reason] = (window, written + 1, 0)
        return True

    def write(self, topic: str, record: Record, seq: int) -> None:
        self.emit(topic, record.model_dump_json().encode(), seq)

    def fail(self, err: Exception) -> None:
        if self.failed is None:
            log.error("recorder: stopped recording after an error: %s: %s", type(err).__name__, err)
        self.failed = f"{type(err).__name__}: {err}"
