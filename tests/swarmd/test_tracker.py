"""The tracker alone: commands in, what the vehicle can follow out. No sockets, no clocks."""

from __future__ import annotations

import math

import pytest

from swarmd.vehicle.base import VehicleCommand
from swarmd.vehicle.model import VehicleModel
from swarmd.vehicle.tracker import Tracker
from swarmd.workspace import Workspace

WS = Workspace(20.0, 20.0)
MODEL = VehicleModel()


def test_turn_rates_are_cut_to_the_vehicles() -> None:
    tracker = Tracker(MODEL, WS)
    out = tracker.track(VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=1.5), (10, 10), 0.0, 0.0)
    assert out.yaw_rate == pytest.approx(MODEL.turn_rate_max)
    out = tracker.track(VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=-3.0), (10, 10), 0.0, 0.1)
    assert out.yaw_rate == pytest.approx(-MODEL.turn_rate_max)


@pytest.mark.parametrize(
    # At 19 m: room 1 m - margin 0.5 m - 0.045 m it may gain at accel_max in command_lead_s.
    ("north", "expected"),
    [(10.0, 3.0), (19.0, 1.045), (19.5, 0.0), (19.9, 0.0)],
)
def test_speed_towards_an_edge_stops_short_of_it(north: float, expected: float) -> None:
    tracker = Tracker(MODEL, WS)
    out = tracker.track(VehicleCommand(velocity_en=(0.0, 5.0)), (10.0, north), math.pi / 2, 0.0)
    assert out.velocity_en is not None
    assert out.velocity_en[1] == pytest.approx(expected, abs=0.01)
    # Away from the edge is never cut.
    away = tracker.track(VehicleCommand(velocity_en=(0.0, -2.0)), (10.0, north), 0.0, 0.0)
    assert away.velocity_en == pytest.approx((0.0, -2.0))


def test_the_edge_deadlock_becomes_a_recovery_and_hands_back() -> None:
    tracker = Tracker(MODEL, WS)
    pos, heading = (10.0, 19.6), math.pi / 2  # at the north edge, facing it
    t = 0.0
    out = None
    while t < 5.0:
        flip = 1.0 if int(t / 2.0) % 2 == 0 else -1.0
        out = tracker.track(
            VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=1.5 * flip), pos, heading, t
        )
        if out.recovering:
            break
        t += 0.1
    assert out is not None and out.recovering
    # Pinned at the edge, the shorter watchdog: nothing there but the edge to wait for.
    assert MODEL.edge_watchdog_s <= t <= MODEL.edge_watchdog_s + 0.2
    # Facing the edge, the way in is behind: it reverses.
    assert out.forward < 0.0
    # Once inside by recovery_m, the controller's commands count again.
    inside = (10.0, 20.0 - MODEL.edge_margin_m - MODEL.recovery_m)
    back = tracker.track(
        VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=0.5), inside, heading, t + 1
    )
    assert not back.recovering and back.yaw_rate == pytest.approx(0.5)
    assert tracker.recoveries == 1


def test_edge_braking_allows_for_a_stale_position_and_the_speed_it_has() -> None:
    # Under load the position is 0.3 s old and the next target lands 0.3 s later: at 1.5 m/s
    # that is 0.9 m the rover still covers, so braking starts that much earlier.
    tracker = Tracker(MODEL, WS)
    command = VehicleCommand(velocity_en=(0.0, 1.5))
    fresh = tracker.track(command, (10.0, 17.5), math.pi / 2, 0.0, (0.0, 0.0), 0.0)
    stale = tracker.track(command, (10.0, 17.5), math.pi / 2, 0.0, (0.0, 1.5), 0.3)
    assert fresh.velocity_en is not None and stale.velocity_en is not None
    assert fresh.velocity_en[1] == pytest.approx(1.5)
    room = 2.5 - MODEL.edge_margin_m - 1.5 * 0.6 - 0.5 * MODEL.accel_max * 0.36
    assert stale.velocity_en[1] == pytest.approx(math.sqrt(2 * MODEL.decel_max * room))
    # Moving away from the edge, the speed it has takes no room from the way in.
    away = tracker.track(command, (10.0, 17.5), math.pi / 2, 0.0, (0.0, -1.5), 0.3)
    assert away.velocity_en is not None and away.velocity_en[1] == pytest.approx(1.5)


def test_the_long_watchdog_in_the_open_and_when_sent_inwards() -> None:
    # Stuck in the open, or at the edge but sent inwards: the full watchdog_s.
    for pos, command in (
        ((10.0, 10.0), VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=0.5)),
        ((10.0, 19.6), VehicleCommand(velocity_en=(0.0, -1.0))),
    ):
        tracker = Tracker(MODEL, WS)
        fired = next(
            k * 0.1
            for k in range(60)
            if tracker.track(command, pos, math.pi / 2, k * 0.1).recovering
        )
        assert MODEL.watchdog_s <= fired <= MODEL.watchdog_s + 0.2


def test_outside_the_field_recovers_at_once() -> None:
    tracker = Tracker(MODEL, WS)
    out = tracker.track(VehicleCommand(velocity_en=(1.0, 0.0)), (20.3, 10.0), 0.0, 0.0)
    assert out.recovering and out.forward < 0.0  # facing east, out of the east edge: reverse


def test_turning_in_place_towards_the_target_is_progress() -> None:
    tracker = Tracker(MODEL, WS)
    heading = 0.0
    for k in range(40):  # 4 s turning from East to North at 0.4 rad/s, not moving
        out = tracker.track(VehicleCommand(velocity_en=(0.0, 1.0)), (10.0, 10.0), heading, k * 0.1)
        assert not out.recovering
        heading = min(math.pi / 2, heading + 0.04)


def test_a_new_direction_after_standing_still_gets_its_own_turn() -> None:
    # Easing into the east edge facing it (the cut speed still above nothing, the rover
    # hardly moving) for 1.5 s, then sent north along it: the pivot is progress towards the
    # new command, not more of the old stall (it was backed off mid-pivot; CI, load 3).
    tracker = Tracker(MODEL, WS)
    pos, heading, t = (19.0, 10.0), 0.0, 0.0
    while t < 1.5:
        assert not tracker.track(VehicleCommand(velocity_en=(1.5, 0.0)), pos, heading, t).recovering
        t += 0.1
    while heading < math.pi / 2:
        out = tracker.track(VehicleCommand(velocity_en=(1.5, 1.0)), pos, heading, t)
        assert not out.recovering, t
        heading += 0.08
        t += 0.1
    assert tracker.recoveries == 0


def test_targets_that_keep_swinging_round_still_end_in_a_recovery() -> None:
    # Sent east, then west, then east... every 1.5 s while it turns in place and never
    # drives: each new direction gets its turn, but not for ever.
    tracker = Tracker(MODEL, WS)
    heading, t, fired = 0.0, 0.0, None
    while t < 10.0:
        east = int(t / 1.5) % 2 == 0
        command = VehicleCommand(velocity_en=(1.0 if east else -1.0, 0.0))
        if tracker.track(command, (10.0, 10.0), heading, t).recovering:
            fired = t
            break
        goal = 0.0 if east else math.pi
        heading += max(-0.08, min(0.08, goal - heading))
        t += 0.1
    assert fired is not None
    assert MODEL.watchdog_s <= fired <= 3.0 * MODEL.watchdog_s + 0.2


def test_pivoting_towards_the_planned_path_is_progress() -> None:
    # A unicycle command whose planned path lies behind: the rover pivots at 0.8 rad/s for
    # about 4 s (twice the watchdog); turning towards the path is progress, no recovery.
    tracker = Tracker(MODEL, WS)
    heading = 0.0
    path = ((9.0, 10.0), (8.0, 10.0), (7.0, 10.0))  # due west of (10, 10)
    for k in range(40):
        command = VehicleCommand(velocity_en=(1.0, 0.0), path_en=path, yaw_rate=0.0)
        out = tracker.track(command, (10.0, 10.0), heading, k * 0.1)
        assert not out.recovering, k
        heading = min(math.pi - 0.1, heading + 0.08)
    assert tracker.recoveries == 0


def test_a_recovery_never_backs_off_towards_an_edge() -> None:
    # Stuck 1.8 m from the west edge, facing east: backing off "the way it came" would drive
    # it out of the field (the mavlink coverage run's fence breach). The goal stays inside.
    tracker = Tracker(MODEL, WS)
    pos = (1.8, 10.0)
    for k in range(40):
        out = tracker.track(VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=0.5), pos, 0.0, k * 0.1)
        if out.recovering:
            break
    assert out.recovering
    # Facing east, its goal inside the field is ahead: it drives forward, never reverses west.
    assert out.forward > 0.0


def test_a_stop_or_no_command_is_never_stuck() -> None:
    tracker = Tracker(MODEL, WS)
    for k in range(50):
        assert not tracker.track(VehicleCommand(), (10.0, 10.0), 0.0, k * 0.1).recovering


def _arc(radius: float, speed: float, points: int) -> tuple[tuple[float, float], ...]:
    """A left arc from (10, 10) heading East, one point per 0.1 s at `speed`."""
    out = []
    for i in range(1, points + 1):
        angle = speed * 0.1 * i / radius
        out.append((10.0 + radius * math.sin(angle), 10.0 + radius * (1.0 - math.cos(angle))))
    return tuple(out)


def test_a_planned_path_is_followed_not_ignored() -> None:
    # The command says straight on (yaw rate 0) but the planned path bends left: the path
    # is what the planner cleared, so the tracker turns onto it at the arc's own rate.
    tracker = Tracker(MODEL, WS)
    command = VehicleCommand(velocity_en=(1.0, 0.0), path_en=_arc(4.0, 1.0, 20), yaw_rate=0.0)
    out = tracker.track(command, (10.0, 10.0), 0.0, 0.0)
    assert out.yaw_rate == pytest.approx(1.0 / 4.0, rel=0.05)
    assert 0.9 < out.forward <= 1.0
    # A path point far behind: turn in place towards it first.
    back = VehicleCommand(velocity_en=(1.0, 0.0), path_en=((8.0, 10.5), (7.0, 11.0)), yaw_rate=0.0)
    out = tracker.track(back, (10.0, 10.0), 0.0, 0.1)
    assert out.forward == 0.0 and out.yaw_rate == pytest.approx(MODEL.turn_rate_max)


def test_following_a_path_in_closed_loop_stays_on_it() -> None:
    tracker = Tracker(MODEL, WS)
    path = _arc(4.0, 1.0, 60)
    pos, heading = (10.0, 10.0), 0.0
    worst = 0.0
    for step in range(40):
        # The path as the planner would re-send it: what is left of it past the nearest point.
        nearest = min(range(len(path)), key=lambda i: math.dist(path[i], pos))
        command = VehicleCommand(
            velocity_en=(math.cos(heading), math.sin(heading)),
            path_en=path[nearest + 1 :],
            yaw_rate=0.0,
        )
        out = tracker.track(command, pos, heading, step * 0.1)
        heading += out.yaw_rate * 0.1
        pos = (
            pos[0] + out.forward * 0.1 * math.cos(heading),
            pos[1] + out.forward * 0.1 * math.sin(heading),
        )
        worst = max(worst, abs(math.dist(pos, (10.0, 14.0)) - 4.0))
    assert worst < 0.15


def test_skid_steer_shares_the_motors_on_the_planned_arc() -> None:
    # The controller's unicycle asks 2 m/s with a full-rate turn (a 2.5 m arc); a skid-steer
    # rover has nothing left for speed at the full rate and would pivot on the spot. Both
    # come down together: within the motors' budget, on the same arc.
    tracker = Tracker(MODEL, WS)
    out = tracker.track(VehicleCommand(velocity_en=(2.0, 0.0), yaw_rate=0.8), (10, 10), 0.0, 0.0)
    assert out.forward > 0.5
    assert out.forward + MODEL.speed_max * abs(out.yaw_rate) / MODEL.turn_rate_max == (
        pytest.approx(MODEL.speed_max)
    )
    assert out.yaw_rate / out.forward == pytest.approx(0.8 / 2.0)
    # Within the budget, or a turn in place, nothing changes; nor without skid steer.
    gentle = tracker.track(VehicleCommand(velocity_en=(1.0, 0.0), yaw_rate=0.2), (10, 10), 0.0, 0.1)
    assert (gentle.forward, gentle.yaw_rate) == pytest.approx((1.0, 0.2))
    pivot = tracker.track(VehicleCommand(velocity_en=(0.0, 0.0), yaw_rate=0.8), (10, 10), 0.0, 0.2)
    assert (pivot.forward, pivot.yaw_rate) == pytest.approx((0.0, 0.8))
    steered = Tracker(VehicleModel(skid_steer=False), WS).track(
        VehicleCommand(velocity_en=(2.0, 0.0), yaw_rate=0.8), (10, 10), 0.0, 0.0
    )
    assert (steered.forward, steered.yaw_rate) == pytest.approx((2.0, 0.8))


def test_a_u_turn_along_an_edge_turns_through_the_field() -> None:
    # Driving east 0.46 m from the south edge at 1.9 m/s, sent west: the shorter way round
    # from heading 0 to pi is ambiguous, and through south it left the field while braking.
    tracker = Tracker(MODEL, WS)
    out = tracker.track(
        VehicleCommand(velocity_en=(-2.0, -0.05)), (10.0, 0.46), 0.0, 0.0, (1.9, 0.0)
    )
    assert out.velocity_en is not None
    assert out.velocity_en[1] > 1.0  # first north, into the field
    # Once facing north the rest of the turn is inside: the command as it is.
    after = tracker.track(
        VehicleCommand(velocity_en=(-2.0, 0.0)), (10.0, 1.5), math.pi / 2, 0.1, (0.0, 0.5)
    )
    assert after.velocity_en == pytest.approx((-2.0, 0.0))
    # In the open, or turning away from the edge, nothing changes.
    for pos, heading in (((10.0, 10.0), 0.0), ((10.0, 0.46), 0.2)):
        free = Tracker(MODEL, WS).track(
            VehicleCommand(velocity_en=(-2.0, 0.3)), pos, heading, 0.0, (1.9, 0.0)
        )
        assert free.velocity_en == pytest.approx((-2.0, 0.3))


@pytest.mark.parametrize("field", ["edge_watchdog_s", "command_lead_s"])
@pytest.mark.parametrize("value", [1e308, float(2**63), -1e-300, float("nan")])
def test_the_edge_watchdog_and_command_lead_are_bounded(field: str, value: float) -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match=field):
        VehicleModel(**{field: value})
