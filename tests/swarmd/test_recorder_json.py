"""The tick records' JSON: written without building their models, byte for byte as the
models write them (`swarmd.recorder.inputs.encode_input` / `encode_result`,
`swarmd.recorder.records.timing_json`)."""

from __future__ import annotations

import dataclasses

import pytest

from swarmd.core import AgentCore, TickOutput
from swarmd.effects import Drive, Effect, Publish
from swarmd.inputs import CoreInput, Tick
from swarmd.recorder.inputs import TickIn, TickOut, encode_input, encode_result
from swarmd.recorder.records import Timing, timing_json
from tools.sim.inprocess import InProcessSwarm
from tools.sim.scenario import load_scenario

Seen = list[tuple[Tick, list[Effect], TickOutput]]


class _Watched(AgentCore):
    """A core that keeps every tick it ran, its effects and its output."""

    seen: Seen

    def feed(self, item: CoreInput) -> list[Effect]:
        effects = super().feed(item)
        if isinstance(item, Tick) and self.last_output is not None:
            self.seen.append((item, list(effects), self.last_output))
        return effects


def _ticks() -> Seen:
    scenario = load_scenario("ee-dd").model_copy(update={"duration": 2.0}).with_agents(2)
    swarm = InProcessSwarm(scenario)
    core = swarm.cores["a1"]
    core.__class__ = _Watched
    assert isinstance(core, _Watched)
    core.seen = []
    swarm.run()
    return core.seen


@pytest.mark.parametrize("odd", [None, float("nan"), float("inf"), -float("inf")])
def test_tick_records_are_the_models_bytes(odd: float | None) -> None:
    ticks = _ticks()
    assert ticks and any(output.ck is not None for _, _, output in ticks)
    for seq, (tick, effects, output) in enumerate(ticks):
        if odd is not None:  # the models write NaN / Infinity (not null)
            vehicle = dataclasses.replace(tick.vehicle, heading=odd)
            loop = tick.loop.model_copy(update={"jitter_ms_p99": odd})  # in a nested model
            tick = dataclasses.replace(tick, vehicle=vehicle, loop=loop)
            command = dataclasses.replace(output.command, velocity_en=(odd, 0.0))
            state = output.state.model_copy(update={"metric": odd})
            output = dataclasses.replace(output, metric=odd, command=command, state=state)
        model_in = TickIn.model_construct(seq=seq, input=tick).model_dump_json().encode()
        assert encode_input(seq, tick) == model_in
        if all(isinstance(e, Drive | Publish) for e in effects):  # no other effect: no model
            model_out = TickOut.model_construct(seq=seq, output=output, effects=[])
            assert encode_result(seq, tick, effects, output) == model_out.model_dump_json().encode()


@pytest.mark.parametrize(
    "feed_us", [0.0, 12.5, 1e-7, 123456789.123, 1e300, float("nan"), float("inf"), -0.0]
)
def test_the_timing_record_is_the_models_bytes(feed_us: float) -> None:
    for seq in (0, 7, 2**40):
        model = Timing(seq=seq, feed_us=feed_us, record_us=3.25).model_dump_json().encode()
        assert timing_json(seq, feed_us, 3.25) == model
        assert (
            timing_json(seq, 3.25, feed_us)
            == Timing(seq=seq, feed_us=3.25, record_us=feed_us).model_dump_json().encode()
        )
