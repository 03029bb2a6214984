"""A recorded core with no-go zones replays bit for bit: zones at the segment's start come
from the header, zones that arrive later from the recorded inputs."""

from __future__ import annotations

from pathlib import Path

from core_inputs import settings, tick
from test_core_zones import put_zone, zone

from swarmd.core import AgentCore
from swarmd.inputs import CoreInput
from swarmd.recorder import McapRecorder
from tools.logs.replay import replay_logs


def test_zones_in_the_header_and_in_the_inputs_replay_exactly(tmp_path: Path) -> None:
    config_zone = ((0.7, 0.1), (0.9, 0.1), (0.8, 0.3))
    core = AgentCore(settings(no_go_zones=(config_zone,)), zones=[zone("old")])
    clock = {"now": 0}
    recorder = McapRecorder(tmp_path, core, keep=10, flush_interval=0.0, clock=lambda: clock["now"])
    for step in range(30):
        now = step * 0.1
        clock["now"] = round(now * 1e9)
        items: list[CoreInput] = [tick(now, (5.0 + 0.2 * step, 5.0))]
        if step == 10:
            items.append(put_zone(zone("new", polygon=((0.1, 0.6), (0.3, 0.6), (0.2, 0.8))), now))
        if step == 20:
            items.append(put_zone(zone("old", revision=1, status="cleared"), now))
        for item in items:
            recorder.record_input(item)
            recorder.record_result(item, core.feed(item))
    recorder.close()
    assert recorder.failed is None
    assert [z.id for z in core.zones.active()] == ["new"] and len(core.no_go_zones()) == 2
    reports = replay_logs([tmp_path])
    assert len(reports) == 1 and reports[0].ok, reports[0].describe()
    assert reports[0].ticks == 30
