"""A real `swarmd` on the MAVLink rover simulator: the no-go zones become exclusion fences on
the autopilot, from the config at start and from `swarmctl zone` at run time, and a clear
takes its fence down again (uploaded, enabled and read back each time)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from fleet_support import Fleet, Observer, RoverAndDaemon, connect_args, run_swarmctl

from swarmd.geodesy import GeoFrame
from tools.mavsim import RoverSimulator

pytestmark = pytest.mark.slow
SWARM = "tf"
ORIGIN = (-35.363261, 149.165230)
INCLUSION, EXCLUSION = 5001, 5002


@pytest.fixture
def rover(rover_daemon: Callable[..., RoverAndDaemon]) -> RoverAndDaemon:
    pond = [[20.0, 20.0], [26.0, 20.0], [23.0, 26.0]]
    return rover_daemon(SWARM, ORIGIN, (5.0, 5.0), zones=[{"id": "pond", "polygon_m": pond}])


def fence_commands(sim: RoverSimulator) -> list[int]:
    return [int(item.command) for item in sim.fence.items]


def wait(condition: Callable[[], bool], timeout: float, what: str, fleet: Fleet) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}\n{fleet.logs()}")
        time.sleep(0.1)


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code, out, err = run_swarmctl(args, capsys)
    return code, out + err


def test_zones_become_exclusion_fences_and_clear_again(
    rover: tuple[RoverSimulator, Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    sim, fleet, _ = rover
    config_fence = [INCLUSION] * 4 + [EXCLUSION] * 3
    wait(lambda: fence_commands(sim) == config_fence, 30.0, "the config zone's fence", fleet)
    # The fence is enabled with its action after the upload is read back: wait for that too
    # (CI at load: the points were in, the enable not yet).
    wait(
        lambda: sim.fence.enabled and sim.fence.params.get("FENCE_ACTION") == 2.0,
        30.0,
        "the fence enabled with action Hold",
        fleet,
    )
    assert sim.fence.enabled and sim.fence.params["FENCE_ACTION"] == 2.0
    connect = connect_args(fleet)
    code, out = run(
        ["zone", "add", "--id", "rocks", "--polygon", "0.1,0.5", "0.3,0.5", "0.3,0.7", *connect],
        capsys,
    )
    assert code == 0, out
    wait(
        lambda: fence_commands(sim) == [*config_fence, EXCLUSION, EXCLUSION, EXCLUSION],
        20.0,
        "the operator zone's fence",
        fleet,
    )
    # The vertices went up where the zone is: (0.1, 0.5) units is (3 m, 15 m) east/north.
    first = sim.fence.items[7]
    east, north = GeoFrame(*ORIGIN).to_en(first.x / 1e7, first.y / 1e7)  # the workspace's
    assert abs(east - 3.0) < 0.05 and abs(north - 15.0) < 0.05
    code, out = run(["zone", "clear", "--id", "rocks", *connect], capsys)
    assert code == 0, out
    wait(lambda: fence_commands(sim) == config_fence, 20.0, "the fence without rocks", fleet)
    log = fleet.daemons["rover1"].log_text()
    assert "fence of 10 vertices uploaded, enabled (Hold) and verified" in log
