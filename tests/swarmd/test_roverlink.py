"""RoverLink's table, directly: MAVLink messages in (real bytes, parsed), messages and phase out.

No sockets, no threads, no sleeps: time is whatever `now` the test passes.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmd.geodesy import workspace_from_corners
from swarmd.vehicle import ardurover as ar
from swarmd.vehicle.base import STOP, VehicleCommand
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.roverlink import TRANSITIONS, Event, LinkStep, Phase, RoverLink

SW = (-35.3640, 149.1640)
NE = (-35.3600, 149.1690)
ORIGIN = (-35.363261, 149.165230)
EAST = VehicleCommand(velocity_en=(1.0, 0.0))

_autopilot = mav.MAVLink(None, srcSystem=1, srcComponent=1)
_parser = mav.MAVLink(None, srcSystem=245, srcComponent=191)


def wire(msg: Any) -> Any:
    """The message as the driver gets it: packed by the autopilot, parsed back."""
    parsed = _parser.parse_buffer(bytes(msg.pack(_autopilot)))
    assert parsed and len(parsed) == 1
    return parsed[0]


def heartbeat(mode: int, armed: bool) -> Any:
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return wire(mav.MAVLink_heartbeat_message(10, 3, base, mode, 4, 3))


def origin() -> Any:
    return wire(
        mav.MAVLink_gps_global_origin_message(
            round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7), 584000, 0
        )
    )


def local(boot_ms: int, x: float = 10.0, y: float = 20.0) -> Any:
    return wire(mav.MAVLink_local_position_ned_message(boot_ms, x, y, 0.0, 0.0, 0.0, 0.0))


def ack(command: int, result: int = 0) -> Any:
    return wire(mav.MAVLink_command_ack_message(command, result, 0, 0, 245, 191))


def kinds(step: LinkStep) -> list[str]:
    return [m.get_type() for m in step.messages]


def commands(step: LinkStep) -> list[tuple[int, float]]:
    return [
        (int(m.command), float(m.param2)) for m in step.messages if m.get_type() == "COMMAND_LONG"
    ]


class Rover:
    """A link under test and the autopilot's side of the conversation, with a hand clock."""

    def __init__(self, **overrides: object) -> None:
        fields: dict[str, object] = {"allow_arm": True, "connection": "tcp:127.0.0.1:5760"}
        fields.update(overrides)
        frame, ws = workspace_from_corners(*SW, *NE)
        self.link = RoverLink(MavlinkConfig(**fields), frame, ws)
        self.now = 100.0
        self.boot_ms = 60_000

    def feed(self, msg: Any, dt: float = 0.01) -> LinkStep:
        self.now += dt
        return self.link.feed(msg, self.now)

    def tick(self, dt: float = 0.01) -> LinkStep:
        self.now += dt
        return self.link.tick(self.now)

    def telemetry(self) -> LinkStep:
        self.boot_ms += 200
        return self.feed(local(self.boot_ms))

    def active(self) -> None:
        """Drive the link from nothing to active, answering as ArduRover does."""
        assert self.link.phase is Phase.WAITING
        self.feed(heartbeat(ar.MODE_MANUAL, False))
        assert self.link.phase is Phase.SETUP
        self.feed(origin())
        self.telemetry()
        step = self.tick()
        assert (ar.CMD_DO_SET_MODE, float(ar.MODE_GUIDED)) in commands(step)
        self.feed(ack(ar.CMD_DO_SET_MODE))
        self.feed(heartbeat(ar.MODE_GUIDED, False))
        step = self.tick()
        assert (ar.CMD_ARM_DISARM, 0.0) in commands(step)
        self.feed(ack(ar.CMD_ARM_DISARM))
        self.feed(heartbeat(ar.MODE_GUIDED, True))
        self.tick()
        assert self.link.phase is Phase.ACTIVE and self.link.commanding(self.now)


def test_the_table_names_every_phase_and_only_phases() -> None:
    assert set(TRANSITIONS) == set(Phase)
    for row in TRANSITIONS.values():
        assert all(isinstance(e, Event) and isinstance(p, Phase) for e, p in row.items())
    # Only a human's doing leads to an override; a reboot never does.
    into_override = {
        e for row in TRANSITIONS.values() for e, p in row.items() if p is Phase.OVERRIDE
    }
    assert into_override == {Event.HUMAN_MODE_CHANGE, Event.HUMAN_DISARM}


def test_waiting_then_setup_then_active_and_targets_go_out() -> None:
    rover = Rover()
    step = rover.tick()
    assert step.phase is Phase.WAITING and kinds(step) == ["HEARTBEAT"]
    assert rover.link.state(rover.now, 0.0).phase == "waiting_for_autopilot"
    # A GCS heartbeat is not an autopilot.
    rover.feed(wire(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
    assert rover.link.phase is Phase.WAITING
    rover.active()
    step = rover.link.command(EAST, rover.now)
    assert kinds(step) == ["SET_POSITION_TARGET_LOCAL_NED"]
    assert step.messages[0].type_mask == ar.MASK_VELOCITY


def test_never_arms_when_not_allowed() -> None:
    rover = Rover(allow_arm=False)
    rover.feed(heartbeat(ar.MODE_GUIDED, False))
    rover.feed(origin())
    rover.telemetry()
    for _ in range(5):
        step = rover.tick(1.0)
        rover.telemetry()
        assert all(c != ar.CMD_ARM_DISARM for c, _ in commands(step))
    assert rover.link.phase is Phase.SETUP and "arm" in rover.link.note


def test_a_human_mode_change_is_an_override_and_nothing_more_goes_out() -> None:
    rover = Rover()
    rover.active()
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    # Judged by the next time_boot_ms: same boot, so a human's doing.
    rover.telemetry()
    assert rover.link.phase is Phase.OVERRIDE
    assert "HOLD" in rover.link.override_reason
    for _ in range(3):
        step = rover.link.command(EAST, rover.now)
        rover.telemetry()
        assert "SET_POSITION_TARGET_LOCAL_NED" not in kinds(step)
        assert all(c != ar.CMD_DO_SET_MODE for c, _ in commands(rover.tick(1.0)))
    # The operator resumes: setup selects GUIDED again.
    rover.link.resume(rover.now)
    assert rover.link.phase is Phase.SETUP
    rover.telemetry()
    assert (ar.CMD_DO_SET_MODE, float(ar.MODE_GUIDED)) in commands(rover.tick())


def test_a_human_mode_change_without_telemetry_is_still_an_override() -> None:
    rover = Rover()
    rover.active()
    rover.feed(heartbeat(ar.MODE_MANUAL, True))
    assert not rover.link.commanding(rover.now)
    rover.feed(heartbeat(ar.MODE_MANUAL, True), dt=1.0)
    rover.tick(1.5)
    assert rover.link.phase is Phase.OVERRIDE


@pytest.mark.parametrize("policy", ["resume", "operator"])
def test_a_reboot_is_not_an_override_and_setup_runs_again(policy: str) -> None:
    rover = Rover(reboot_policy=policy)
    rover.active()
    # What a reboot looks like: MANUAL and disarmed, then time_boot_ms from near zero.
    rover.feed(heartbeat(ar.MODE_MANUAL, False))
    assert not rover.link.commanding(rover.now)
    rover.boot_ms = 1_000
    step = rover.feed(local(rover.boot_ms))
    assert rover.link.phase is Phase.REBOOTED
    assert rover.link.tm.origin is None  # the EKF origin is asked for again
    assert step.phase is Phase.REBOOTED
    assert rover.link.commands.pending(ar.CMD_SET_MESSAGE_INTERVAL)  # rates asked for again
    rover.tick()
    assert rover.link.phase is Phase.REBOOTED  # until a HEARTBEAT says the mode
    rover.feed(heartbeat(ar.MODE_MANUAL, False))
    if policy == "operator":
        rover.telemetry()
        rover.tick()
        assert rover.link.phase is Phase.REBOOTED
        rover.link.resume(rover.now)
    else:
        rover.tick()
    assert rover.link.phase is Phase.SETUP
    rover.feed(origin())
    rover.telemetry()
    assert (ar.CMD_DO_SET_MODE, float(ar.MODE_GUIDED)) in commands(rover.tick())
    assert rover.link.counters.rejected.get("human_override", 0) == 0


def test_initialising_is_a_reboot() -> None:
    rover = Rover()
    rover.active()
    rover.feed(heartbeat(ar.MODE_INITIALISING, False))
    assert rover.link.phase is Phase.REBOOTED


def test_stop_asks_for_hold_and_is_stopped_only_once_acknowledged() -> None:
    rover = Rover()
    rover.active()
    step = rover.link.stop(rover.now)
    assert step.phase is Phase.STOPPING
    assert (ar.CMD_DO_SET_MODE, float(ar.MODE_HOLD)) in commands(step)
    rover.tick(0.1)
    assert rover.link.phase is Phase.STOPPING
    rover.feed(ack(ar.CMD_DO_SET_MODE))
    assert rover.link.phase is Phase.STOPPED and rover.link.mode == ar.MODE_HOLD
    # Our own HOLD is no override; driving again undoes it.
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.telemetry()
    assert rover.link.phase is Phase.STOPPED
    rover.link.command(EAST, rover.now)
    assert rover.link.phase is Phase.SETUP


def test_stop_without_an_ack_retries_within_the_bound_then_zero_velocity() -> None:
    rover = Rover()
    rover.active()
    config = rover.link.config
    sent = len(commands(rover.link.stop(rover.now)))
    # HOLD is asked again every stop_retry_s (rounded up to this hand clock's 0.11 s steps)
    # for stop_ack_timeout_s / stop_retry_s tries.
    for _ in range(2 * math.ceil(config.stop_ack_timeout_s / 0.1)):
        step = rover.tick(0.1)
        fed = rover.telemetry()
        sent += len([c for c, _ in commands(step) + commands(fed) if c == ar.CMD_DO_SET_MODE])
        if rover.link.phase is Phase.STOPPED:
            break
    assert rover.link.phase is Phase.STOPPED
    assert sent == max(1, math.floor(config.stop_ack_timeout_s / config.stop_retry_s))
    last = (step.messages + fed.messages)[-1]
    assert last.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert last.type_mask == ar.MASK_VELOCITY_YAW


def test_stop_under_override_is_ignored() -> None:
    rover = Rover()
    rover.active()
    rover.feed(heartbeat(ar.MODE_MANUAL, True))
    rover.telemetry()
    step = rover.link.stop(rover.now)
    assert step.phase is Phase.OVERRIDE and not commands(step)


def test_link_lost_then_back_resumes_but_a_changed_mode_is_an_override() -> None:
    rover = Rover()
    rover.active()
    rover.tick(2.5)
    assert rover.link.phase is Phase.LINK_LOST
    assert not rover.link.commanding(rover.now)
    rover.telemetry()
    assert rover.link.phase is Phase.SETUP
    rover.feed(heartbeat(ar.MODE_GUIDED, True))
    rover.tick()
    assert rover.link.phase is Phase.ACTIVE
    # Again, and this time a failsafe put it in HOLD meanwhile.
    rover.tick(2.5)
    rover.feed(heartbeat(ar.MODE_HOLD, True))
    rover.tick()
    assert rover.link.phase is Phase.SETUP
    rover.telemetry()
    assert rover.link.phase is Phase.OVERRIDE


def test_stop_before_any_autopilot() -> None:
    rover = Rover()
    step = rover.link.stop(rover.now)
    assert step.phase is Phase.STOPPED and not commands(step)


def test_commands_never_go_out_while_stale() -> None:
    rover = Rover()
    rover.active()
    rover.feed(heartbeat(ar.MODE_GUIDED, True), dt=2.1)  # heartbeats, but no position
    step = rover.link.command(STOP, rover.now)
    assert rover.link.phase is Phase.ACTIVE and not rover.link.commanding(rover.now)
    assert step.messages[0].type_mask == ar.MASK_VELOCITY_YAW  # hold in place
