"""`swarmctl bench recorder`: what the flight recorder costs per control tick (issue #17).

One robot's inputs and results are taken from an in-process swarm of N agents (so the robot
hears N - 1 peers), with every peer's state before each tick as the daemon hears them over
Zenoh (the in-process simulator hands the cores no states), then fed again and again through
the recorder alone, as the daemon feeds it. Printed: the recorder's time per tick (p50,
p99, mean: everything the loop thread spends in `record_input`/`record_result`, JSON, MCAP
framing, compression, flushes and rotations included), the part of it that is encoding
(JSON and msgpack), the core's own time per tick for scale, and the bytes written per tick;
with the machine's load, since the numbers are upper bounds on a shared machine.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from protocol import codec, keys
from protocol.models import AgentState
from swarmd.effects import Effect, Publish
from swarmd.inputs import CoreInput, Received, Tick
from swarmd.recorder import McapRecorder, encode_input, encode_result, is_tick, result_topic
from swarmd.recorder.writer import COMPRESSION, COMPRESSIONS
from tools.errors import UserError


@dataclass(frozen=True)
class RecorderCost:
    agents: int
    ticks: int
    inputs_per_tick: float
    record_us: tuple[float, float, float]
    """Recorder time per tick: p50, p99, mean (microseconds)."""
    cpu_us: float
    """The recorder's mean CPU time per tick (microseconds): steadier than the wall-clock
    times on a busy machine, which count the time other processes ran."""
    json_us: float
    """Mean encoding time per tick (microseconds), a part of `record_us`."""
    core_us: float
    """The core's mean time per tick when the inputs were first fed (microseconds)."""
    bytes_per_tick: float
    compression: str
    messages_per_tick: float = 0.0
    """MCAP messages written per tick (the `mcap` writer's cost is per message)."""

    def describe(self) -> str:
        p50, p99, mean = self.record_us
        return (
            f"recorder, {self.agents} agents ({self.inputs_per_tick:.1f} inputs per tick, "
            f"{self.ticks} ticks, {self.compression}): per tick p50 {p50:.0f} us, p99 "
            f"{p99:.0f} us, mean {mean:.0f} us, CPU {self.cpu_us:.0f} us (encoding "
            f"{self.json_us:.0f} us); core "
            f"{self.core_us:.0f} us per tick; {self.bytes_per_tick:.0f} B and "
            f"{self.messages_per_tick:.1f} MCAP messages per tick on disk"
        )


Fed = list[tuple[CoreInput, list[Effect]]]


def capture(agents: int, duration: float) -> tuple[Any, Fed, float]:
    """Runs the ee-dd scenario in process; returns a1's core, what it was fed with what it
    returned, and the core's mean time per tick (seconds)."""
    from tools.sim.inprocess import InProcessSwarm
    from tools.sim.scenario import load_scenario

    scenario = load_scenario("ee-dd").model_copy(update={"duration": duration})
    swarm = InProcessSwarm(scenario.with_agents(agents))
    core = swarm.cores["a1"]
    fed: Fed = []
    latest: dict[str, AgentState] = {}
    spent = [0.0]

    class Capture:
        def __init__(self, agent: str, core: Any) -> None:
            self.agent, self.core = agent, core

        def feed(self, item: CoreInput) -> list[Effect]:
            mine = self.agent == "a1"
            if mine and isinstance(item, Tick):
                # A daemon also hears every peer's state each tick (the sim has no states).
                for state in latest.values():
                    key = keys.state_key("sim", state.agent)
                    heard = Received(key, codec.encode(state), item.now)
                    fed.append((heard, self.core.feed(heard)))
            start = time.perf_counter()
            result = self.core.feed(item)
            if mine:
                spent[0] += time.perf_counter() - start
                fed.append((item, result))
            else:
                for effect in result:
                    if isinstance(effect, Publish) and isinstance(effect.message, AgentState):
                        latest[self.agent] = effect.message
            return result

        def __getattr__(self, name: str) -> Any:
            return getattr(self.core, name)

    for agent, each in list(swarm.cores.items()):
        swarm.cores[agent] = Capture(agent, each)  # type: ignore[assignment]
    swarm.run()
    ticks = sum(1 for item, _ in fed if is_tick(item))
    return core, fed, spent[0] / max(1, ticks)


def message_count(path: Path) -> int:
    """The MCAP messages in a finished file, from its summary's statistics."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        return 0
    return int(summary.statistics.message_count)


def measure(
    agents: int = 6, duration: float = 20.0, repeats: int = 3, compression: str = COMPRESSION
) -> RecorderCost:
    core, fed, core_s = capture(agents, duration)
    per_tick: list[float] = []
    written = 0
    ticks = 0
    with tempfile.TemporaryDirectory() as folder:
        # A huge segment time: rotations (each with its snapshot) happen every 30 s of wall
        # time in the daemon, far apart; here they would dominate a short run.
        recorder = McapRecorder(
            Path(folder), core, segment_s=1e9, keep=1000, compression=compression
        )
        cpu_start = time.thread_time()
        for _ in range(repeats):
            spent = 0.0
            for item, result in fed:
                start = time.perf_counter()
                recorder.record_input(item)
                recorder.record_result(item, result)
                spent += time.perf_counter() - start
                if is_tick(item):
                    per_tick.append(spent)
                    spent = 0.0
                    ticks += 1
        recorder.close()
        cpu_s = (time.thread_time() - cpu_start) / max(1, ticks)
        if recorder.failed is not None:
            raise RuntimeError(f"the recorder failed: {recorder.failed}")
        written = sum(p.stat().st_size for p in Path(folder).glob("*.mcap"))
        messages = sum(message_count(p) for p in Path(folder).glob("*.mcap"))
    start = time.perf_counter()
    for _ in range(repeats):
        for seq, (item, result) in enumerate(fed):
            encode_input(seq, item)
            if result_topic(item, result) is not None:
                encode_result(seq, item, result, core.last_output if is_tick(item) else None)
    json_s = (time.perf_counter() - start) / max(1, ticks)
    per_tick.sort()
    return RecorderCost(
        agents=agents,
        ticks=ticks,
        inputs_per_tick=len(fed) * repeats / max(1, ticks),
        record_us=(
            statistics.median(per_tick) * 1e6,
            per_tick[int(0.99 * (len(per_tick) - 1))] * 1e6,
            statistics.fmean(per_tick) * 1e6,
        ),
        cpu_us=cpu_s * 1e6,
        json_us=json_s * 1e6,
        core_us=core_s * 1e6,
        bytes_per_tick=written / max(1, ticks),
        compression=compression,
        messages_per_tick=messages / max(1, ticks),
    )


def recorder(
    agents: Annotated[list[int], typer.Option(help="Swarm sizes to measure.")] = [2, 6, 16],  # noqa: B006
    duration: Annotated[float, typer.Option(help="Simulated seconds per swarm.")] = 20.0,
    compression: Annotated[
        list[str], typer.Option(help=f"Chunk compressions to compare: {', '.join(COMPRESSIONS)}.")
    ] = [COMPRESSION],  # noqa: B006
) -> None:
    """What the flight recorder costs per control tick, at several swarm sizes."""
    unknown = sorted(set(compression) - set(COMPRESSIONS))
    if unknown:
        raise UserError(f"unknown compression {', '.join(unknown)}; choose from {COMPRESSIONS}")
    load = os.getloadavg()
    typer.echo(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    for n in agents:
        for name in compression:
            typer.echo(measure(n, duration, compression=name).describe())
