"""A HOLD of the autopilot's own fence is a fence breach, never a human override.

RoverLink's table directly (as `test_roverlink`): real MAVLink bytes parsed, a hand clock.
"""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_roverlink import EAST, Rover, ack, commands, heartbeat, kinds, wire

from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.rover_fence import FenceStage
from swarmd.vehicle.roverlink import Phase


def fence_status(breached: bool, count: int = 1) -> Any:
    kind = mav.FENCE_BREACH_BOUNDARY if breached else mav.FENCE_BREACH_NONE
    return wire(mav.MAVLink_fence_status_message(int(breached), count, kind, 1234))


def fenced_rover(**overrides: object) -> Rover:
    rover = Rover(**overrides)
    rover.active()
    # As after the upload, params and read-back (test_mavlink_driver runs the real thing).
    rover.link.fence.stage = FenceStage.VERIFIED
    return rover


def assert_held_by_the_fence(rover: Rover) -> None:
    assert rover.link.phase is Phase.FENCE
    state = rover.link.state(rover.now, rover.now)
    assert not state.human_override and state.phase == "fence_breach"
    assert "fence breach 1" in state.detail and not state.commanding
    step = rover.link.command(EAST, rover.now)
    assert "SET_POSITION_TARGET_LOCAL_NED" not in kinds(step)
    assert rover.link.counters.rejected.get("human_override", 0) == 0


def test_fence_status_before_the_next_position_makes_it_a_breach() -> None:
    rover = fenced_rover()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.feed(fence_status(True))
    rover.telemetry()
    assert_held_by_the_fence(rover)
    # The operator's resume hands back: setup selects GUIDED again.
    rover.link.resume(rover.now)
    assert rover.link.phase is Phase.SETUP
    rover.telemetry()
    assert (ar.CMD_DO_SET_MODE, float(ar.MODE_GUIDED)) in commands(rover.tick())


def test_with_the_fence_up_a_hold_waits_for_fence_status_to_say_whose_it_was() -> None:
    rover = fenced_rover()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.telemetry()
    rover.telemetry()
    assert rover.link.phase is Phase.ACTIVE and not rover.link.commanding(rover.now)
    rover.feed(fence_status(True))
    assert_held_by_the_fence(rover)


def test_a_hold_with_the_fence_clear_is_a_human_override() -> None:
    rover = fenced_rover()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.feed(fence_status(False, count=0))
    rover.telemetry()
    assert rover.link.phase is Phase.OVERRIDE


def test_no_fence_status_at_all_is_judged_a_human_after_the_link_timeout() -> None:
    rover = fenced_rover()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.telemetry()
    rover.tick(2.5)
    assert rover.link.phase is Phase.OVERRIDE


def test_a_hold_judged_a_humans_turns_into_a_breach_when_fence_status_comes() -> None:
    rover = Rover()
    rover.active()  # the fence not verified: the HOLD is judged at the next position
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.telemetry()
    assert rover.link.phase is Phase.OVERRIDE
    rover.feed(fence_status(True))
    assert rover.link.phase is Phase.FENCE
    assert not rover.link.state(rover.now, rover.now).human_override


def test_a_human_taking_the_rover_after_a_breach_is_an_override() -> None:
    rover = fenced_rover()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.feed(fence_status(True))
    assert rover.link.phase is Phase.FENCE
    rover.feed(heartbeat(ar.MODE_MANUAL, True))
    rover.telemetry()
    assert rover.link.phase is Phase.OVERRIDE


@pytest.mark.parametrize("policy", ["resume", "operator"])
def test_the_breach_policy(policy: str) -> None:
    rover = fenced_rover(fence_breach_policy=policy, fence_resume_s=3.0)
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.feed(fence_status(True))
    assert rover.link.phase is Phase.FENCE
    rover.feed(fence_status(True), dt=1.0)
    rover.telemetry()
    rover.tick(1.0)
    assert rover.link.phase is Phase.FENCE  # 2 s in: still held either way
    rover.telemetry()
    rover.tick(1.5)
    expected = Phase.SETUP if policy == "resume" else Phase.FENCE
    assert rover.link.phase is expected
    if policy == "resume":
        rover.telemetry()
        assert (ar.CMD_DO_SET_MODE, float(ar.MODE_GUIDED)) in commands(rover.tick())


def test_fence_status_is_asked_for_at_the_telemetry_rate() -> None:
    rover = Rover()
    step = rover.feed(heartbeat(ar.MODE_MANUAL, False))
    sent = []
    for _ in range(10):  # one command in flight at a time: acknowledge each
        longs = [m for m in step.messages if m.get_type() == "COMMAND_LONG"]
        sent += longs
        step = rover.feed(ack(int(longs[0].command))) if longs else rover.tick()
    intervals = {
        int(m.param1): float(m.param2)
        for m in sent
        if int(m.command) == ar.CMD_SET_MESSAGE_INTERVAL
    }
    # One FENCE_STATUS per telemetry period (the driver default, the loop rate).
    expected = 1e6 / MavlinkConfig().telemetry_hz
    assert intervals[mav.MAVLINK_MSG_ID_FENCE_STATUS] == pytest.approx(expected)
