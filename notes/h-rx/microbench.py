"""Per-piece thread CPU, min of 7 runs: decode of a peer's state and c_k, the swarm sum's
drop + receive of a part, the peer table's accept_ck, held_key of a state key, and recording
one received message. Inputs from a `capture.py` file.

    cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=<tree> python <copy>/microbench.py IN.pkl
"""

from __future__ import annotations

import pickle
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def best_us(f: Callable[[], Any], n: int = 2000) -> float:
    best = float("inf")
    for _ in range(7):
        start = time.thread_time_ns()
        for _ in range(n):
            f()
        best = min(best, (time.thread_time_ns() - start) / n / 1e3)
    return best


def main() -> None:
    from agents.basis import CosineBasis
    from agents.intent import dequantize_path
    from agents.swarm_sum import SwarmSum
    from protocol import codec
    from swarmd.admission import held_key
    from swarmd.inputs import Received
    from swarmd.peers import PeerTable
    from swarmd.recorder import McapRecorder
    from tools.sim.inprocess import InProcessSwarm
    from tools.sim.scenario import load_scenario

    with open(sys.argv[1], "rb") as f:
        inputs = pickle.load(f)["inputs"]
    received = [i for i in inputs if type(i) is Received]
    state = next(i for i in received if i.key.endswith("/state") and i.now > 5)
    ck = next(i for i in received if i.key.endswith("/ck") and i.now > 5)
    bounds = (1.0, 1.0)
    print(
        f"decode state      {best_us(lambda: codec.decode(state.payload, bounds=bounds)):7.2f} us"
    )
    print(f"decode c_k        {best_us(lambda: codec.decode(ck.payload, bounds=bounds)):7.2f} us")
    message = codec.decode(ck.payload)
    coefficients = message.as_array()
    path = dequantize_path(message.plan, (1.0, 1.0))
    total = SwarmSum(CosineBasis(10, (1.0, 1.0)), 0.1, 60.0)

    def part() -> None:
        total.receive(message.agent, coefficients, message.weight, path)

    print(f"sum drop+receive  {best_us(part, 500):7.2f} us ({path.shape[0]} plan points)")
    table = PeerTable("a1", 5.0, 10, coefficient_bound=1e6)
    print(
        "accept_ck         "
        f"{best_us(lambda: table.accept_ck('a2', 0, 0.0, 1.0, coefficients, 0.0)):7.2f} us"
    )
    held = best_us(lambda: held_key(state.key, state.payload, "sim", "a1"))
    print(f"held_key (state)  {held:7.2f} us")
    core = InProcessSwarm(load_scenario("ee-dd").with_agents(16)).cores["a1"]
    items = received[:2000]
    with tempfile.TemporaryDirectory() as folder:
        recorder = McapRecorder(Path(folder), core, segment_s=1e9, keep=1000)

        def record() -> None:
            for item in items:
                recorder.record_input(item)
                recorder.record_result(item, [])

        print(f"record received   {best_us(record, 1) / len(items):7.2f} us")
        recorder.close()


if __name__ == "__main__":
    main()
