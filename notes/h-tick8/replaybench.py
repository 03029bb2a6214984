"""In-process replay bench: feed a captured input list (`capture.py`) or every input of a
recorded run (a log folder, e.g. a daemon of a 16-daemon fleet) through a fresh core (a1's,
or the one the recording's header rebuilds) and a `McapRecorder`, as the daemon's loop does,
and print thread CPU per tick per function (inclusive, outermost call only; the minimum over
REPEATS runs) and the core's metric.

    cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=<tree> python <copy>/replaybench.py IN [REPEATS]

IN: a `capture.py` pickle or a log folder.

Run it from /tmp with PYTHONPATH set to the base or the branch, alternating.
"""

from __future__ import annotations

import functools
import importlib
import pickle
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TIMED = [
    "swarmd.core:AgentCore.feed",
    "swarmd.core:AgentCore._received",
    "swarmd.core:AgentCore._take_ck",
    "swarmd.core:AgentCore._tick",
    "swarmd.core:AgentCore._already_held",
    "swarmd.admission:admit",
    "protocol.codec:decode",
    "protocol.codec:encode",
    "swarmd.control_step:ControlStep._take_into_sum",
    "agents.swarm_sum:SwarmSum.receive",
    "agents.swarm_sum:SwarmSum.drop",
    "swarmd.peers:PeerTable.accept_ck",
    "swarmd.recorder.encoder:RecordEncoder.record_input",
    "swarmd.recorder.encoder:RecordEncoder.record_result",
    "swarmd.recorder.writer:McapRecorder.emit",
    "swarmd.recorder.writer:McapRecorder.after_result",
    "swarmd.recorder.inputs:encode_input",
    "swarmd.recorder.inputs:encode_result",
    "swarmd.recorder.inputs:encode_received",
    "swarmd.local_planning:LocalPlanning.plan",
    "swarmd.recorder.writer:McapRecorder._write_batch",
    "swarmd.recorder.messages:ChunkAppender.add",
    "swarmd.recorder.inputs:encode_batch",
    "swarmd.recorder.encoder:RecordEncoder.write",
    "zstandard:compress",
    "mcap.writer:Writer.flush",
]

totals: dict[str, int] = {}
calls: dict[str, int] = {}
active: set[str] = set()


def wrap(name: str, fn: Any) -> Any:
    split = name == "RecordEncoder.record_result"  # ticks and messages apart

    @functools.wraps(fn)
    def timed(*args: Any, **kwargs: Any) -> Any:
        if name in active:
            return fn(*args, **kwargs)
        label = f"{name}[{type(args[1]).__name__}]" if split else name
        active.add(name)
        start = time.thread_time_ns()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[label] = totals.get(label, 0) + time.thread_time_ns() - start
            calls[label] = calls.get(label, 0) + 1
            active.discard(name)

    return timed


def install() -> None:
    for spec in TIMED:
        module_name, path = spec.split(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            continue
        owner: Any = module
        parts = path.split(".")
        for part in parts[:-1]:
            owner = getattr(owner, part, None)
            if owner is None:
                break
        if owner is None or not hasattr(owner, parts[-1]):
            continue
        original = getattr(owner, parts[-1])
        timed = wrap(path, original)
        setattr(owner, parts[-1], timed)
        if owner is module:  # functions imported by name elsewhere
            for other in list(sys.modules.values()):
                for attr, value in list(getattr(other, "__dict__", {}).items()):
                    if value is original:
                        setattr(other, attr, timed)


def run(inputs: list[Any], agents: int, duration: float, log: Any = None) -> tuple[int, float, int]:
    from protocol import codec
    from swarmd.effects import Publish
    from swarmd.inputs import Tick
    from swarmd.recorder import McapRecorder
    from tools.sim.inprocess import InProcessSwarm
    from tools.sim.scenario import load_scenario

    if log is not None:
        core = log.build_core()
    else:
        scenario = load_scenario("ee-dd").model_copy(update={"duration": duration})
        core = InProcessSwarm(scenario.with_agents(agents)).cores["a1"]
    ticks = 0
    with tempfile.TemporaryDirectory() as folder:
        recorder = McapRecorder(Path(folder), core, segment_s=1e9, keep=1000)
        totals.clear()
        calls.clear()
        start = time.thread_time_ns()
        for item in inputs:
            recorder.record_input(item)
            effects = core.feed(item)
            recorder.record_result(item, effects)
            for effect in effects:
                if isinstance(effect, Publish):
                    codec.encode(effect.message)
            if isinstance(item, Tick):
                ticks += 1
        spent = time.thread_time_ns() - start
        recorder.close()
        assert recorder.failed is None, recorder.failed
    return ticks, core.last_metric, spent


def load_log(folder: str) -> dict[str, Any]:
    from swarmd.recorder import group_runs

    segments = group_runs([Path(folder)])[0]
    inputs = [e.decode_input()[1] for s in segments for e in s.entries() if e.is_input]
    return {"log": segments[0], "inputs": inputs}


def main() -> None:
    if Path(sys.argv[1]).is_dir():
        data = load_log(sys.argv[1])
    else:
        with open(sys.argv[1], "rb") as f:
            data = pickle.load(f)
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    install()
    best: dict[str, float] = {}
    best_total = float("inf")
    metric = None
    for _ in range(repeats):
        ticks, metric, spent = run(
            data["inputs"], data.get("agents", 0), data.get("duration", 0.0), data.get("log")
        )
        best_total = min(best_total, spent / ticks / 1e3)
        for name, ns in totals.items():
            best[name] = min(best.get(name, float("inf")), ns / ticks / 1e3)
    print(f"ticks {ticks} last_metric {metric!r} total {best_total:.0f} us/tick")
    for name in sorted(best, key=lambda n: -best[n]):
        print(f"{best[name]:9.1f} us/tick {calls[name] / ticks:6.1f} calls/tick  {name}")


if __name__ == "__main__":
    main()
