"""Issue #6: every daemon records its core's inputs and outputs; replay reproduces them exactly.

A unit part records an in-process swarm (the daemon's own `AgentCore`, rotated into small
segments) and replays it; a fleet part records three real daemons on loopback, kills one
with SIGKILL mid-run, and replays every log, including one edited by hand.
"""

from __future__ import annotations

import json
import pickle
import statistics
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fleet_support import Fleet, Observer
from recording_shell import RecordingShell

from protocol import codec, keys
from protocol.models import Event, LoopStats, OperatorCommand, Region
from swarmd.inputs import Tick
from swarmd.recorder import (
    FORMAT,
    HEADER,
    SNAPSHOT,
    Entry,
    LogError,
    LogFile,
    McapRecorder,
    SnapshotError,
    decode_input,
    encode_result,
    find_logs,
    restore,
    rewrite,
    snapshot,
)
from swarmd.recorder.inputs import BATCHED_TOPICS, BINARY_INPUTS, decode_batch
from swarmd.recorder.snapshot import CoreSnapshot
from swarmd.vehicle.base import VehicleState
from tools.logs.logplot import write_plots
from tools.logs.replay import first_difference, replay_logs
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import load_scenario

SWARM = "t6"
AGENTS = ["r1", "r2", "r3"]
VICTIM = "r3"


def record_in_process(
    folder: Path, duration: float, max_bytes: int, flush_interval: float = 0.0
) -> dict[str, McapRecorder]:
    scenario = load_scenario("ee-dd").model_copy(update={"duration": duration})
    scenario = scenario.with_agents(3)
    swarm = InProcessSwarm(scenario)
    clock = {"now": 0}
    recorders = {}
    for agent, core in list(swarm.cores.items()):
        recorder = McapRecorder(
            folder,
            core,
            max_bytes=max_bytes,
            keep=100,
            flush_interval=flush_interval,
            clock=lambda: clock["now"],
        )
        recorders[agent] = recorder
        swarm.cores[agent] = RecordingShell(core, recorder)  # type: ignore[assignment]
    original_read = {a: v.read for a, v in swarm.vehicles.items()}

    def reader(agent: str) -> Any:
        def read(now: float) -> Any:
            clock["now"] = round(now * 1e9)  # the sim's time is the log's time
            return original_read[agent](now)

        return read

    for agent, vehicle in swarm.vehicles.items():
        vehicle.read = reader(agent)  # type: ignore[method-assign]
    swarm.run()
    for recorder in recorders.values():
        recorder.close()
    return recorders


def test_in_process_recording_replays_bit_for_bit(tmp_path: Path) -> None:
    recorders = record_in_process(tmp_path, duration=12.0, max_bytes=100_000)
    for recorder in recorders.values():
        assert recorder.failed is None
        assert len(recorder.files_written) >= 3, "small max_bytes should rotate"
    reports = replay_logs([tmp_path])
    assert len(reports) == 3
    for report in reports:
        assert report.ok, report.describe()
        assert report.ticks == 121 and report.checked >= report.inputs
        assert not report.truncated

    # Each rotated file starts with a snapshot: a later segment alone replays too.
    later = sorted(recorders["a1"].files_written)[2]
    alone = replay_logs([later])
    assert alone[0].ok and alone[0].ticks > 0, alone[0].describe()
    assert "snapshot" in " ".join(alone[0].notes)

    # --until stops on the shared timeline (the sim's clock here).
    part = replay_logs([tmp_path], until=5.0)
    assert all(r.ok and 45 <= r.ticks <= 52 for r in part), [r.describe() for r in part]


def test_edited_input_reports_divergence(tmp_path: Path) -> None:
    record_in_process(tmp_path / "logs", duration=4.0, max_bytes=10 * 1024 * 1024)
    source = next(p for p in find_logs([tmp_path / "logs"]) if p.name.startswith("a2_"))
    edited = tmp_path / "edited.mcap"
    seq = edit_tick(source, edited, tick=17)
    report = replay_logs([edited])[0]
    assert report.divergence is not None, report.describe()
    assert report.divergence.tick == 17 and report.divergence.seq == seq
    assert report.divergence.topic == "/swarmd/out/tick"
    assert report.divergence.path.startswith("output.")
    assert report.divergence.recorded != report.divergence.replayed

    # A log with an admitted input missing does not replay as if nothing happened: what the
    # missing input changed shows as a divergence.
    # (A c_k: a peer's state far off may change nothing the planner does.)
    gappy = tmp_path / "gap.mcap"
    missing = next(
        e.sequence
        for e in LogFile.open(source).entries()
        if e.is_input and e.sequence >= 40 and b"/ck" in e.data
    )
    rewrite(source, gappy, lambda e: None if e.is_input and e.sequence == missing else e.data)
    report = replay_logs([gappy])[0]
    assert not report.ok and report.divergence is not None, report.describe()


def write_format_2(source: Path, target: Path) -> None:
    """`source` in the layout of ``swarmd-mcap/2``: one MCAP message per received input."""
    from mcap.writer import CompressionType, Writer

    from swarmd.recorder.format import register_channels
    from swarmd.recorder.snapshot import SNAPSHOT_MEDIA_TYPE

    log_file = LogFile.open(source)
    with target.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="swarmd 2")
        writer.add_metadata(HEADER, {**log_file.header, "format": "swarmd-mcap/2"})
        assert log_file.snapshot is not None
        writer.add_attachment(
            create_time=0,
            log_time=0,
            name=SNAPSHOT,
            media_type=SNAPSHOT_MEDIA_TYPE,
            data=log_file.snapshot,
        )
        channels = register_channels(writer)
        for entry in log_file.entries():
            writer.add_message(
                channels[entry.topic],
                log_time=entry.log_time,
                data=entry.data,
                publish_time=entry.log_time,
                sequence=entry.sequence,
            )
        writer.finish()


def test_received_inputs_are_batched_and_old_layout_reads_the_same(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    # No timed flushes (each writes the batch held so far): one batch per tick at most.
    record_in_process(
        tmp_path / "logs", duration=4.0, max_bytes=10 * 1024 * 1024, flush_interval=1e9
    )
    source = next(p for p in find_logs([tmp_path / "logs"]) if p.name.startswith("a1_"))
    with source.open("rb") as f:
        by_topic: dict[str, int] = {}
        for _, channel, _ in make_reader(f).iter_messages():
            by_topic[channel.topic] = by_topic.get(channel.topic, 0) + 1
    assert "/swarmd/in/received" not in by_topic
    assert 0 < by_topic["/swarmd/in/received_batch"] <= by_topic["/swarmd/in/tick"] + 1
    new = list(LogFile.open(source).entries())
    assert sum(e.topic == "/swarmd/in/received" for e in new) > by_topic["/swarmd/in/tick"]
    seqs = [e.sequence for e in new if e.is_input]
    assert seqs == sorted(seqs), "split batches keep the order inputs were fed"

    old = tmp_path / "old" / source.name
    old.parent.mkdir()
    write_format_2(source, old)
    assert LogFile.open(old).header["format"] == "swarmd-mcap/2"
    assert list(LogFile.open(old).entries()) == new
    report = replay_logs([old])[0]
    assert report.ok and report.ticks > 30, report.describe()

    unknown = tmp_path / "future.mcap"
    rewrite(old, unknown)  # a copy, then its format made one this code does not know
    text = unknown.read_bytes().replace(b"swarmd-mcap/2", b"swarmd-mcap/9")
    unknown.write_bytes(text)
    with pytest.raises(LogError, match="swarmd-mcap/9"):
        LogFile.open(unknown)

    # A batch that is not one is named, not read as inputs that are not there.
    broken = tmp_path / "broken.mcap"
    with broken.open("wb") as stream:
        from mcap.writer import Writer

        from swarmd.recorder.format import register_channels

        writer = Writer(stream)
        writer.start(profile="", library="test")
        writer.add_metadata(HEADER, LogFile.open(source).header)
        channels = register_channels(writer)
        writer.add_message(
            channels["/swarmd/in/received_batch"],
            log_time=1,
            data=b"\x93\x01\x02\x03",
            publish_time=1,
            sequence=5,
        )
        writer.finish()
    with pytest.raises(LogError, match="sequence 5"):
        list(LogFile.open(broken).entries())


def test_snapshot_is_json_data_and_restores_the_core_exactly() -> None:
    scenario = load_scenario("ee-dd").model_copy(update={"duration": 3.0}).with_agents(2)
    swarm = InProcessSwarm(scenario)
    swarm.run()
    core = swarm.cores["a1"]
    data = snapshot(core)
    document = json.loads(data)  # plain JSON, validated by its schema on load
    assert document["format"] == "swarmd-snapshot/1"
    assert document["state"]["peers"]["$object"] == "swarmd.peers.PeerTable"
    assert "properties" in CoreSnapshot.model_json_schema()
    copy = restore(data)
    assert snapshot(copy) == data
    # The restored core goes on exactly like the original.
    loop = LoopStats(
        rate_hz=10.0, ticks=0, overruns=0, jitter_ms_p99=0.0, last_tick_ms=0.0, rejected=0
    )
    for n in range(20):
        vehicle = VehicleState(stamp=4.0 + n / 10, position_en=(0.3 + n / 100, 0.4))
        tick = Tick(4.0 + n / 10, 1e9 + n / 10, vehicle, loop)
        mine = encode_result(n, tick, core.feed(tick), core.last_output)
        assert mine == encode_result(n, tick, copy.feed(tick), copy.last_output)


def test_snapshot_refuses_code_and_foreign_objects() -> None:
    scenario = load_scenario("ee-dd").model_copy(update={"duration": 1.0}).with_agents(1)
    document = json.loads(snapshot(InProcessSwarm(scenario).cores["a1"]))
    evil = dict(document)
    evil["state"] = {**document["state"], "peers": {"$object": "os.system", "attrs": {}}}
    with pytest.raises(SnapshotError, match=r"os\.system"):
        restore(json.dumps(evil).encode())
    with pytest.raises(SnapshotError, match="not a swarmd-snapshot/1"):
        restore(pickle.dumps(object()))
    evil["state"] = {**document["state"], "phi_revision": {"$model": "BaseModel", "data": {}}}
    with pytest.raises(SnapshotError, match="not a protocol message"):
        restore(json.dumps(evil).encode())


def test_received_fast_path_writes_the_bytes_encode_input_writes() -> None:
    import msgpack

    from swarmd.inputs import Received
    from swarmd.recorder.inputs import encode_input, encode_received

    packer = msgpack.Packer(use_bin_type=True)
    for item in (
        Received("sim/a2/state", b"\x93\x01\x02\x03", 0.1 + 0.2, "put"),
        Received("sim/a3/ck", bytes(range(256)) * 3, float("nan"), "reply"),
    ):
        for seq in (0, 7, 2**33):
            assert encode_received(seq, item, packer) == encode_input(seq, item)
            assert encode_received(seq, item) == encode_input(seq, item)


def test_first_difference_is_bitwise() -> None:
    assert first_difference({"a": [1.0, 0.0]}, {"a": [1.0, -0.0]}) == ("a[1]", 0.0, -0.0)
    assert first_difference({"a": float("nan")}, {"a": float("nan")}) is None
    assert first_difference({"a": 1}, {"a": 1.0}) == ("a", 1, 1.0)
    assert first_difference({"a": [1]}, {"a": [1, 2]}) == ("a.length", 1, 2)


def edit_tick(source: Path, target: Path, tick: int, delta: float = 0.01) -> int:
    """Copy a log, moving the vehicle of the `tick`-th tick input; returns that input's seq."""
    seen = {"ticks": 0, "seq": -1}

    def transform(entry: Entry) -> bytes:
        if entry.topic != "/swarmd/in/tick":
            return entry.data
        n = seen["ticks"]
        seen["ticks"] += 1
        if n != tick:
            return entry.data
        record = json.loads(entry.data)
        record["input"]["vehicle"]["position_en"][0] += delta
        seen["seq"] = record["seq"]
        return json.dumps(record).encode()

    rewrite(source, target, transform)
    assert seen["seq"] >= 0
    return seen["seq"]


# -- real daemons -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fleet_logs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Path]]:
    root = tmp_path_factory.mktemp("recfleet")
    overrides = {a: {"record": {"enabled": True}} for a in AGENTS}
    fleet = Fleet(root, SWARM, AGENTS, overrides)
    fleet.start()
    observer = Observer(SWARM, fleet.endpoints)
    try:
        observer.wait_for(
            lambda s: len(s) == 3 and all(len(x.peers) == 2 for x in s.values()),
            120.0,
            "3 recording daemons counting each other",
            fleet,
        )
        time.sleep(2.0)
        event = Event(
            id="ee-rec",
            kind="ee",
            status="active",
            position=(0.7, 0.3),
            origin="tester",
            time=time.time(),
            revision=0,
        )
        observer.put(keys.event_key(SWARM, event.id), codec.encode(event))
        observer.wait_for(
            lambda s: len(s) == 3 and all(x.events_known == 1 for x in s.values()),
            60.0,
            "the event everywhere",
            fleet,
        )
        time.sleep(2.0)
        command = OperatorCommand(
            id="tab-0",
            operator="tab",
            time=time.time(),
            action="set",
            regions=(Region(polygon=((0.1, 0.1), (0.4, 0.1), (0.4, 0.4))),),
            revision=0,
        )
        observer.put(keys.command_key(SWARM, "tab"), codec.encode(command))
        observer.wait_for(
            lambda s: len(s) == 3 and all(x.command_id == "tab-0" for x in s.values()),
            60.0,
            "the command everywhere",
            fleet,
        )
        time.sleep(2.0)
        fleet.daemons[VICTIM].kill()
        observer.wait_for(
            lambda s: all(a in s and VICTIM not in s[a].peers for a in AGENTS if a != VICTIM),
            60.0,
            "the others to drop the killed daemon",
            fleet,
        )
        time.sleep(2.0)
    finally:
        observer.close()
        codes = fleet.stop_all()
    assert all(codes[a] == 0 for a in AGENTS if a != VICTIM), (codes, fleet.logs())
    yield fleet, root


def logs_of(root: Path, agent: str) -> list[Path]:
    return find_logs([root / f"{agent}-data"])


@pytest.mark.slow
def test_daemon_logs_carry_schemas(fleet_logs: tuple[Fleet, Path]) -> None:
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader, make_reader

    _, root = fleet_logs
    for agent in AGENTS:
        paths = logs_of(root, agent)
        assert len(paths) == 1, paths
        with paths[0].open("rb") as f:
            if agent == VICTIM:
                # No summary after SIGKILL: read it as a stream, up to the cut.
                reader: Any = NonSeekingReader(f)
                messages = []
                with pytest.raises(EndOfFile):
                    for item in reader.iter_messages(log_time_order=False):
                        messages.append(item)
            else:
                reader = make_reader(f)
                summary = reader.get_summary()
                assert summary is not None and summary.schemas and summary.channels
                messages = list(reader.iter_messages())
                f.seek(0)
                metadata = list(make_reader(f).iter_metadata())
                assert metadata[0].name == HEADER and metadata[0].metadata["format"] == FORMAT
                config = json.loads(metadata[0].metadata["config"])
                assert config["agent"] == agent and config["record"]["enabled"] is True
        assert len(messages) > 100
        topics = set()
        for schema, channel, message in messages:
            topics.add(channel.topic)
            if channel.topic in BINARY_INPUTS:  # bytes from the bus, unchanged
                assert schema is None and channel.message_encoding == "msgpack"
                assert decode_input(channel.topic, message.data)[0] >= 0
                continue
            if channel.topic in BATCHED_TOPICS:  # a tick's bytes from the bus, in one message
                assert schema is None and channel.message_encoding == "msgpack"
                batch = decode_batch(message.data)
                assert batch and batch[0][1] == message.sequence
                for _, sequence, data in batch:
                    topics.add(BATCHED_TOPICS[channel.topic])
                    assert decode_input(BATCHED_TOPICS[channel.topic], data)[0] == sequence
                continue
            assert schema is not None and schema.encoding == "jsonschema"
            json.loads(schema.data)
            assert channel.message_encoding == "json"
            json.loads(message.data)
        assert {
            "/swarmd/in/tick",
            "/swarmd/in/received",
            "/swarmd/in/link",
            "/swarmd/out/tick",
            "/swarmd/out/effects",
            "/swarmd/phi",
            "/swarmd/timing",
        } <= topics


@pytest.mark.slow
def test_daemon_logs_replay_exactly(fleet_logs: tuple[Fleet, Path]) -> None:
    _, root = fleet_logs
    reports = {r.agent: r for r in replay_logs([root / f"{a}-data" for a in AGENTS])}
    assert sorted(reports) == AGENTS
    for agent, report in reports.items():
        assert report.ok, report.describe()
        assert report.ticks > 30, report.describe()
        assert report.truncated == (agent == VICTIM), report.describe()
    assert reports[VICTIM].ticks < reports["r1"].ticks
    # The killed daemon's log is readable on its own too.
    alone = replay_logs(logs_of(root, VICTIM))
    assert alone[0].ok and alone[0].ticks == reports[VICTIM].ticks


@pytest.mark.slow
def test_daemon_log_edit_is_caught(fleet_logs: tuple[Fleet, Path], tmp_path: Path) -> None:
    _, root = fleet_logs
    source = logs_of(root, "r1")[0]
    edited = tmp_path / "r1-edited.mcap"
    seq = edit_tick(source, edited, tick=25, delta=0.05)
    report = replay_logs([edited])[0]
    assert report.divergence is not None, report.describe()
    assert (report.divergence.tick, report.divergence.seq) == (25, seq), report.describe()
    assert report.divergence.topic == "/swarmd/out/tick"


@pytest.mark.slow
def test_daemon_recording_overhead_and_figures(
    fleet_logs: tuple[Fleet, Path], tmp_path: Path
) -> None:
    _, root = fleet_logs
    log_file = LogFile.open(logs_of(root, "r1")[0])
    timings = [json.loads(e.data) for e in log_file.entries() if e.topic == "/swarmd/timing"]
    record_us = statistics.median(t["record_us"] for t in timings)
    feed_us = statistics.median(t["feed_us"] for t in timings)
    print(f"recording: median {record_us:.0f} us per tick (core {feed_us:.0f} us)")
    assert record_us < 5000
    written = write_plots([root / f"{a}-data" for a in AGENTS], tmp_path / "plots")
    names = {p.name for p in written}
    assert {"overview.png", "metric.png"} <= names
    assert sum(1 for p in written if p.name.startswith("phase-")) == 3
    summary = json.loads((tmp_path / "plots" / "summary.json").read_text())
    assert [c["message"]["id"] for c in summary["changes"]] == ["ee-rec", "tab-0"]


# -- the live view ----------------------------------------------------------------------------


class _WsClient:
    """Just enough of a WebSocket client to speak the Foxglove protocol in a test."""

    def __init__(self, port: int) -> None:
        import base64
        import os
        import socket

        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
            ).encode()
        )
        self.buffer = b""
        while b"\r\n\r\n" not in self.buffer:
            self.buffer += self.sock.recv(4096)
        head, self.buffer = self.buffer.split(b"\r\n\r\n", 1)
        assert b" 101 " in head.split(b"\r\n")[0], head

    def _read(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(65536)
            assert chunk, "connection closed"
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def frame(self) -> tuple[int, bytes]:
        first, second = self._read(2)
        length = second & 0x7F
        if length == 126:
            length = int.from_bytes(self._read(2), "big")
        elif length == 127:
            length = int.from_bytes(self._read(8), "big")
        return first & 0x0F, self._read(length)

    def send_json(self, message: dict[str, Any]) -> None:
        import os

        data = json.dumps(message).encode()
        mask = os.urandom(4)
        assert len(data) < 126
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        self.sock.sendall(bytes([0x81, 0x80 | len(data)]) + mask + masked)


def test_live_view_streams_recorder_channels() -> None:
    pytest.importorskip("foxglove")
    from swarmd.recorder import LiveRecorder

    scenario = load_scenario("ee-dd").model_copy(update={"duration": 1.0}).with_agents(1)
    swarm = InProcessSwarm(scenario)
    core = swarm.cores["a1"]
    live = LiveRecorder(core, port=0)
    try:
        client = _WsClient(live.port)
        channels: dict[str, int] = {}
        deadline = time.monotonic() + 5.0
        while "/a1/swarmd/out/tick" not in channels and time.monotonic() < deadline:
            opcode, data = client.frame()
            if opcode == 1:
                message = json.loads(data)
                if message.get("op") == "advertise":
                    for channel in message["channels"]:
                        assert channel["encoding"] == "json"
                        assert channel["schemaEncoding"] == "jsonschema"
                        channels[channel["topic"]] = channel["id"]
        assert "/a1/swarmd/in/tick" in channels and "/a1/swarmd/location" in channels
        client.send_json(
            {
                "op": "subscribe",
                "subscriptions": [{"id": 7, "channelId": channels["/a1/swarmd/out/tick"]}],
            }
        )
        swarm.cores["a1"] = RecordingShell(core, live)  # type: ignore[assignment]
        received = None
        deadline = time.monotonic() + 5.0
        while received is None and time.monotonic() < deadline:
            swarm.run()
            client.sock.settimeout(1.0)
            try:
                opcode, data = client.frame()
            except TimeoutError:
                continue
            if opcode == 2 and data[0] == 1:  # binary messageData
                assert int.from_bytes(data[1:5], "little") == 7
                received = json.loads(data[13:])
        assert received is not None and received["output"]["state"]["agent"] == "a1"
    finally:
        live.close()


def test_foxglove_bridge_takes_swarm_messages() -> None:
    pytest.importorskip("foxglove")
    from tools.ops.foxglove import FoxgloveBridge

    scenario = load_scenario("ee-dd").model_copy(update={"duration": 1.0}).with_agents(1)
    core = InProcessSwarm(scenario).cores["a1"]
    loop = LoopStats(
        rate_hz=10.0, ticks=0, overruns=0, jitter_ms_p99=0.0, last_tick_ms=0.0, rejected=0
    )
    vehicle = VehicleState(stamp=0.0, position_en=(0.5, 0.5), lat=45.0, lon=7.0)
    core.feed(Tick(0.0, time.time(), vehicle, loop))
    output = core.last_output
    assert output is not None and output.ck is not None
    bridge = FoxgloveBridge(port=0)
    try:
        bridge.state(output.state)
        bridge.ck(output.ck)
        bridge.event(
            Event(
                id="e1",
                kind="dd",
                status="active",
                position=(0.2, 0.2),
                origin="op",
                time=0.0,
                revision=0,
            )
        )
        assert bridge.messages == 4  # state, location, ck, event
        assert {"/a1/state", "/a1/location", "/a1/ck", "/swarm/event"} <= set(bridge._channels)
    finally:
        bridge.stop()


def test_rejections_are_rate_limited(tmp_path: Path) -> None:
    scenario = load_scenario("ee-dd").model_copy(update={"duration": 1.0}).with_agents(1)
    core = InProcessSwarm(scenario).cores["a1"]
    recorder = McapRecorder(tmp_path, core)
    for i in range(1000):
        recorder.record_rejection("ck:decode", f"garbage {i}")
    recorder.close()
    assert recorder.path is not None
    rejections = [
        json.loads(e.data)
        for e in LogFile.open(recorder.path).entries()
        if e.topic == "/swarmd/rejection"
    ]
    assert 5 <= len(rejections) <= 10


def test_received_inputs_held_for_their_batch_are_recorded_as_fed(tmp_path: Path) -> None:
    # Most received inputs return nothing and are encoded only when their batch is written
    # (`McapRecorder.emit_received`); others go the long way. Either way every record reads
    # back as the input fed, in order, also past a full batch and across ticks.
    from swarmd.effects import Log
    from swarmd.inputs import Received
    from swarmd.recorder.inputs import encode_input
    from swarmd.recorder.writer import BATCH_MAX

    scenario = load_scenario("ee-dd").model_copy(update={"duration": 1.0}).with_agents(2)
    core = InProcessSwarm(scenario).cores["a1"]
    recorder = McapRecorder(tmp_path, core, flush_interval=1e9)
    fed: list[Received] = []
    for n in range(BATCH_MAX + 40):
        item = Received(f"swarm/sim/agent/a{n % 7}/state", bytes([n % 256]) * (n % 5), n * 0.01)
        recorder.record_input(item)
        recorder.record_result(item, [Log("info", "noted")] if n % 17 == 0 else [])
        fed.append(item)
    recorder.close()
    assert recorder.failed is None
    (path,) = recorder.files_written
    entries = [e for e in LogFile.open(path).entries() if e.topic == "/swarmd/in/received"]
    assert [e.decode_input() for e in entries] == list(enumerate(fed))
    assert [e.data for e in entries] == [encode_input(seq, item) for seq, item in enumerate(fed)]
