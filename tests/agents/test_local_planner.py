"""The local planner's properties in closed loop: robots that aim at goals (or straight into
zones, walls and each other) through `plan_motion`, moved by the unicycle's exact arcs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.dynamics import Unicycle
from agents.local_planner import (
    PeerMotion,
    PlannerLimits,
    World,
    plan_motion,
    polygon_signed_distance,
    predict_peer,
    yields_to,
)

FIELD = (20.0, 20.0)
LIMITS = PlannerLimits(
    speed=1.5,
    turn_rate=0.8,
    decel=1.2,
    radius=0.3,
    separation=1.0,
    margin=0.1,
    yield_margin=0.3,
)
BLOCK = np.array([[8.0, 8.0], [12.0, 8.0], [12.0, 12.0], [8.0, 12.0]])
TRIANGLE = np.array([[3.0, 14.0], [6.0, 14.0], [5.0, 17.0]])


def _aim(state: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A naive controller: full speed at the goal, turning towards it; its plan straight on."""
    d = goal - state[:2]
    err = math.atan2(d[1], d[0]) - state[2]
    err = math.atan2(math.sin(err), math.cos(err))
    speed = LIMITS.speed if np.linalg.norm(d) > 0.5 else 0.0
    u = np.array([speed, float(np.clip(2.0 * err, -LIMITS.turn_rate, LIMITS.turn_rate))])
    ahead = np.arange(1, 9)[:, None] * 0.1 * speed
    plan = state[None, :2] + ahead * np.array([math.cos(state[2]), math.sin(state[2])])
    return u, plan


def _run(
    starts: dict[str, tuple[float, float]],
    goals: dict[str, tuple[float, float]],
    seconds: float,
    zones: tuple[np.ndarray, ...] = (),
    discs: np.ndarray | None = None,
) -> dict[str, list[np.ndarray]]:
    """Closed loop at 10 Hz; every robot sees the others' state and last rollout."""
    model = Unicycle(speed=LIMITS.speed, turn_rate=LIMITS.turn_rate)
    states = {}
    for agent, start in starts.items():
        d = np.subtract(goals[agent], start)
        states[agent] = np.array([*start, math.atan2(d[1], d[0])])
    velocity = {a: (0.0, 0.0) for a in starts}
    paths: dict[str, np.ndarray | None] = {a: None for a in starts}
    tracks: dict[str, list[np.ndarray]] = {a: [states[a][:2].copy()] for a in starts}
    for _ in range(round(seconds / 0.1)):
        chosen = {}
        for agent in sorted(states):
            u, plan = _aim(states[agent], np.asarray(goals[agent]))
            peers = tuple(
                PeerMotion(
                    other,
                    (float(states[other][0]), float(states[other][1])),
                    velocity[other],
                    path=paths[other],
                )
                for other in sorted(states)
                if other != agent
            )
            local = plan_motion(
                agent,
                states[agent],
                velocity[agent],
                u,
                plan,
                World(FIELD, zones, peers, *(() if discs is None else (discs,))),
                LIMITS,
            )
            chosen[agent] = local
        for agent, local in chosen.items():
            states[agent] = model.step(states[agent], local.control, 0.1)
            v = float(local.control[0])
            velocity[agent] = (v * math.cos(states[agent][2]), v * math.sin(states[agent][2]))
            here = states[agent][None, :2]
            paths[agent] = np.vstack([here, local.path[1:]])
            tracks[agent].append(states[agent][:2].copy())
    return tracks


def _min_gap(tracks: dict[str, list[np.ndarray]]) -> float:
    stacked = np.stack([np.array(tracks[a]) for a in sorted(tracks)])
    gaps = np.linalg.norm(stacked[:, None] - stacked[None, :], axis=-1)
    upper = np.triu_indices(len(tracks), 1)
    return float(np.min(gaps[upper[0], upper[1]]))


def test_signed_distance_is_negative_inside_and_exact_outside() -> None:
    points = np.array([[10.0, 10.0], [13.0, 10.0], [14.0, 15.0], [9.0, 8.5]])
    d = polygon_signed_distance(points, BLOCK)
    np.testing.assert_allclose(d, [-2.0, 1.0, math.hypot(2.0, 3.0), -0.5])
    with pytest.raises(ValueError, match="polygon"):
        polygon_signed_distance(points, BLOCK[:2])
    with pytest.raises(ValueError, match="points"):
        polygon_signed_distance(np.zeros(3), BLOCK)


def test_limits_are_validated() -> None:
    with pytest.raises(ValueError, match="turn_rate"):
        PlannerLimits(speed=1.0, turn_rate=0.0)
    with pytest.raises(ValueError, match="separation"):
        PlannerLimits(speed=1.0, separation=-1.0)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="state"):
        plan_motion("a", np.zeros(4), (0, 0), np.zeros(2), np.zeros((0, 2)), World(FIELD), LIMITS)
    with pytest.raises(ValueError, match="desired"):
        plan_motion("a", np.zeros(3), (0, 0), np.zeros(3), np.zeros((0, 2)), World(FIELD), LIMITS)


def test_a_clear_command_passes_through_unchanged() -> None:
    state = np.array([3.0, 3.0, 0.0])
    u = np.array([0.7, 0.2])
    local = plan_motion("a", state, (0.7, 0.0), u, np.zeros((0, 2)), World(FIELD), LIMITS)
    assert not local.intervened
    np.testing.assert_allclose(local.control, u)


def test_priority_and_prediction() -> None:
    assert yields_to("b", "a") and not yields_to("a", "b")
    peer = PeerMotion("p", (1.0, 1.0), (1.0, 0.0), age=0.5)
    np.testing.assert_allclose(predict_peer(peer, np.array([0.5])), [[2.0, 1.0]])
    # Held: where it is now (its state 0.5 s old, at 1 unit/s), not where it was.
    np.testing.assert_allclose(predict_peer(peer, np.array([0.5]), use_path=False), [[1.5, 1.0]])
    # Braking from there at 2 unit/s^2: 0.1875 on after 0.25 s, at rest 0.25 on from 0.5 s.
    braking = predict_peer(peer, np.array([0.25, 1.0]), use_path=False, decel=2.0)
    np.testing.assert_allclose(braking, [[1.6875, 1.0], [1.75, 1.0]])
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    along = PeerMotion("p", (0.0, 0.0), (0.0, 0.0), path=path, path_dt=0.5, path_age=0.25)
    np.testing.assert_allclose(predict_peer(along, np.array([0.5])), [[1.5, 0.0]])


@pytest.mark.parametrize(
    ("start", "goal"),
    [((2.0, 10.0), (18.0, 10.0)), ((10.0, 2.0), (10.0, 18.0)), ((2.0, 2.0), (18.0, 18.0))],
)
def test_never_enters_an_inflated_zone(
    start: tuple[float, float], goal: tuple[float, float]
) -> None:
    tracks = _run({"a": start}, {"a": goal}, 40.0, zones=(BLOCK, TRIANGLE))
    track = np.array(tracks["a"])
    for zone in (BLOCK, TRIANGLE):
        assert np.min(polygon_signed_distance(track, zone)) >= LIMITS.radius
    # ... and still gets round it.
    assert np.linalg.norm(track[-1] - goal) < 1.5


# DD keep-outs as the core hands them over: (D, 3) rows of centre x, centre y, radius.
DISCS = np.array([[10.0, 10.0, 2.0], [6.0, 13.0, 1.0], [14.0, 7.0, 1.5], [10.0, 4.0, 0.8]])


@pytest.mark.parametrize(
    ("start", "goal"),
    [((2.0, 10.0), (18.0, 10.0)), ((10.0, 1.5), (10.0, 18.0)), ((2.0, 2.0), (18.0, 18.0))],
)
def test_never_enters_an_inflated_keep_out_disc(
    start: tuple[float, float], goal: tuple[float, float]
) -> None:
    tracks = _run({"a": start}, {"a": goal}, 40.0, discs=DISCS)
    track = np.array(tracks["a"])
    gaps = np.hypot(track[:, None, 0] - DISCS[:, 0], track[:, None, 1] - DISCS[:, 1])
    assert np.min(gaps - DISCS[:, 2]) >= LIMITS.radius
    assert np.linalg.norm(track[-1] - goal) < 1.5  # ... and still gets round them


def test_a_robot_inside_a_keep_out_disc_drives_out_and_never_deeper() -> None:
    # A DD landed on the robot: it drives out, each step no deeper, and stays out.
    disc = np.array([[10.0, 10.0, 3.0]])
    tracks = _run({"a": (10.5, 10.0)}, {"a": (10.0, 10.0)}, 20.0, discs=disc)
    gap = np.hypot(*(np.array(tracks["a"]) - disc[0, :2]).T) - disc[0, 2]
    assert gap[0] < -2.0
    inside = gap[:-1] < LIMITS.radius + LIMITS.margin
    assert np.all(np.diff(gap)[inside] >= -1e-9)  # while inside, never deeper than it was
    out = int(np.argmax(gap >= LIMITS.radius))
    assert gap[out] >= LIMITS.radius and out < 100  # out within 10 s
    assert np.all(gap[out:] >= LIMITS.radius)  # and it stays out, though its goal is inside


@pytest.mark.parametrize("goal", [(25.0, 10.0), (-5.0, 3.0), (10.0, 30.0), (4.0, -8.0)])
def test_never_leaves_the_field_when_driven_at_an_edge(goal: tuple[float, float]) -> None:
    track = np.array(_run({"a": (10.0, 10.0)}, {"a": goal}, 20.0)["a"])
    edge = np.minimum(
        np.minimum(track[:, 0], 20.0 - track[:, 0]), np.minimum(track[:, 1], 20.0 - track[:, 1])
    )
    assert np.min(edge) >= LIMITS.radius


def test_head_on_robots_keep_apart_and_both_arrive() -> None:
    starts = {"a": (2.0, 10.0), "b": (18.0, 10.0)}
    goals = {"a": (18.0, 10.0), "b": (2.0, 10.0)}
    tracks = _run(starts, goals, 40.0)
    assert _min_gap(tracks) >= LIMITS.separation
    for agent, goal in goals.items():
        assert np.linalg.norm(tracks[agent][-1] - goal) < 1.0, agent


def test_symmetric_four_robot_crossing_has_no_deadlock() -> None:
    starts = {"a": (2.0, 10.0), "b": (18.0, 10.0), "c": (10.0, 2.0), "d": (10.0, 18.0)}
    goals = {"a": (18.0, 10.0), "b": (2.0, 10.0), "c": (10.0, 18.0), "d": (10.0, 2.0)}
    tracks = _run(starts, goals, 60.0)
    assert _min_gap(tracks) >= LIMITS.separation
    for agent, goal in goals.items():
        assert np.linalg.norm(tracks[agent][-1] - goal) < 1.0, agent


def test_diagonal_four_robot_crossing_around_a_zone() -> None:
    starts = {"a": (3.0, 3.0), "b": (17.0, 17.0), "c": (17.0, 3.0), "d": (3.0, 17.0)}
    goals = {"a": (17.0, 17.0), "b": (3.0, 3.0), "c": (3.0, 17.0), "d": (17.0, 3.0)}
    tracks = _run(starts, goals, 60.0, zones=(BLOCK,))
    assert _min_gap(tracks) >= LIMITS.separation
    for agent, goal in goals.items():
        track = np.array(tracks[agent])
        assert np.min(polygon_signed_distance(track, BLOCK)) >= LIMITS.radius
        assert np.linalg.norm(track[-1] - goal) < 1.0, agent


def test_too_close_already_backs_out_rather_than_closer() -> None:
    # Started 0.6 apart, facing each other: neither may get closer than that.
    tracks = _run({"a": (9.7, 10.0), "b": (10.3, 10.0)}, {"a": (18.0, 10.0), "b": (2.0, 10.0)}, 1.0)
    gaps = np.linalg.norm(np.array(tracks["a"]) - np.array(tracks["b"]), axis=1)
    assert np.all(gaps >= gaps[0] - 1e-9)


def test_same_inputs_same_command() -> None:
    state = np.array([9.0, 10.0, 0.3])
    peers = (PeerMotion("a", (11.0, 10.2), (-1.0, 0.0)),)
    world = World(FIELD, (BLOCK,), peers)
    first = plan_motion(
        "b", state, (1.0, 0.3), np.array([1.5, 0.0]), np.zeros((0, 2)), world, LIMITS
    )
    again = plan_motion(
        "b", state, (1.0, 0.3), np.array([1.5, 0.0]), np.zeros((0, 2)), world, LIMITS
    )
    np.testing.assert_array_equal(first.control, again.control)
    np.testing.assert_array_equal(first.path, again.path)


def test_a_face_to_face_jam_in_a_corner_breaks_up() -> None:
    # The bench's jam (south-west corner): two robots face to face, 1.26 apart (the yielder
    # wants 1.4), each controller aiming through the other (the old planner left both turning
    # in place, dithering). Told how long they have stood,
    # both move off within 5 s, and never come closer than the separation.
    model = Unicycle(speed=LIMITS.speed, turn_rate=LIMITS.turn_rate)
    states = {"r01": np.array([3.5, 2.2, -2.2]), "r02": np.array([2.3, 1.8, 0.3])}
    velocity = {a: (0.0, 0.0) for a in states}
    anchor = {a: (states[a][:2].copy(), 0.0) for a in states}
    moved = {a: 0.0 for a in states}
    least = math.inf
    for tick in range(50):
        now = 0.1 * tick
        chosen = {}
        for agent, other in (("r01", "r02"), ("r02", "r01")):
            u, plan = _aim(states[agent], states[other][:2])
            peer = PeerMotion(other, (float(states[other][0]), float(states[other][1])))
            spot, _ = anchor[agent]
            if np.linalg.norm(states[agent][:2] - spot) > 0.1:
                anchor[agent] = (states[agent][:2].copy(), now)
            stalled = now - anchor[agent][1]
            world = World(FIELD, (), (peer,))
            chosen[agent] = plan_motion(
                agent, states[agent], velocity[agent], u, plan, world, LIMITS, stalled=stalled
            )
        for agent, local in chosen.items():
            states[agent] = model.step(states[agent], local.control, 0.1)
            v = float(local.control[0])
            velocity[agent] = (v * math.cos(states[agent][2]), v * math.sin(states[agent][2]))
        start = {"r01": (3.5, 2.2), "r02": (2.3, 1.8)}
        for agent in states:
            moved[agent] = max(moved[agent], float(np.hypot(*(states[agent][:2] - start[agent]))))
        least = min(least, float(np.linalg.norm(states["r01"][:2] - states["r02"][:2])))
    assert min(moved.values()) > 0.25
    assert least >= LIMITS.separation


def test_with_nothing_lawful_a_robot_does_not_speed_up() -> None:
    # The bench's close pair (seed 8 with zones, 97.4 s, reduced to the one peer that
    # mattered): r08 at 0.75 m/s along the south edge has no move that keeps clear of where
    # r01 (its right of way, 2.4 m away) says it goes. The least penetration was to speed up
    # to 1.5 m/s; r01, which had planned against r08 braking from 0.75 m/s, sped up too, and
    # 0.6 s later the two were 0.31 m apart. Every peer keeps clear of where this robot
    # would stop from the speed it shared: with nothing lawful it must not speed up.
    path = np.array(
        [
            [7.78, 1.28], [7.84, 1.29], [7.91, 1.30], [7.99, 1.32], [8.06, 1.35], [8.12, 1.38],
            [8.19, 1.42], [8.25, 1.46], [8.31, 1.51], [8.36, 1.56], [8.41, 1.62], [8.46, 1.68],
        ]
    )  # fmt: skip
    peer = PeerMotion("r01", (7.86, 1.29), (0.74, 0.13), age=0.1, path=path, path_age=0.2)
    plan = np.array(
        [
            [10.18, 1.01], [10.07, 1.10], [9.96, 1.21], [9.86, 1.32], [9.76, 1.43],
            [9.67, 1.55], [9.58, 1.67], [9.48, 1.78],
        ]
    )  # fmt: skip
    velocity = (-0.633, 0.402)
    local = plan_motion(
        "r08",
        np.array([10.308, 0.921, 2.576]),
        velocity,
        np.array([1.5, -0.8]),
        plan,
        World(FIELD, (), (peer,)),
        LIMITS,
        stalled=0.3,
    )
    assert local.penetration > 0.0  # nothing was lawful
    assert abs(float(local.control[0])) <= math.hypot(*velocity) + 1e-9


def test_the_way_out_never_points_into_an_edge() -> None:
    # The bench's seed 0 (with zones, r07 from 237 s): on the south edge, two peers 1.2-1.6 m
    # to the north; their push outweighed the edge's and the way out pointed south, so the
    # stalled robot turned to face the edge and stood. What is left runs along the edge.
    from agents.way_out import escape_direction

    here = np.array([6.64, 0.59])
    peers = [(np.array([6.4, 1.75]), 1.1), (np.array([5.5, 1.7]), 1.1)]
    out = escape_direction(here, FIELD, 0.4, [], peers, 2.0)
    assert out[1] >= 0.0 and abs(out[0]) > 0.0
    # In a corner, peers from the open side leave no way into either edge.
    corner = escape_direction(
        np.array([19.25, 18.98]), FIELD, 0.4, [], [(np.array([18.0, 18.1]), 1.1)], 2.0
    )
    assert corner[0] <= 0.0 and corner[1] <= 0.0


def _recorded_peer(
    agent: str, position: list[float], velocity: list[float], path: list
) -> PeerMotion:
    return PeerMotion(
        agent, (position[0], position[1]), (velocity[0], velocity[1]), 0.1, np.array(path), 0.1, 0.3
    )


def test_a_robot_standing_in_a_corner_turns_the_short_way_out() -> None:
    # The bench's seed 8 without zones (r07 from 47 s, 5.1 s stationary): in the north-east
    # corner facing north, r02 (its right of way) 1.5 m to the south-west. The way out lies
    # south-west (-2.0 rad): 2.8 rad turning left, 3.5 rad turning right. The keep-right
    # preference (meant for passing) turned the standing robot right, the long way, after
    # it had turned 0.8 rad left; it stood until the stall count ran past 5 s.
    peers = (
        _recorded_peer(
            "r02", [18.05, 18.17], [-0.53, 0.53],
            [[18.21, 18.01], [18.16, 18.06], [18.1, 18.11], [18.05, 18.17], [18.0, 18.22],
             [17.94, 18.27], [17.89, 18.32], [17.84, 18.38], [17.78, 18.43], [17.73, 18.48],
             [17.67, 18.53], [17.62, 18.59]],
        ),
        _recorded_peer(
            "r08", [15.4, 18.82], [-0.32, 0.2],
            [[15.5, 18.76], [15.46, 18.79], [15.43, 18.8], [15.4, 18.82], [15.37, 18.84],
             [15.34, 18.86], [15.3, 18.88], [15.27, 18.9], [15.24, 18.92], [15.21, 18.94],
             [15.17, 18.95], [15.14, 18.97]],
        ),
    )  # fmt: skip
    plan = np.array(
        [[19.0, 19.29], [19.0, 19.44], [19.02, 19.59], [19.04, 19.74], [19.08, 19.88],
         [19.13, 20.02], [19.18, 20.17], [19.23, 20.31]]
    )  # fmt: skip
    local = plan_motion(
        "r07",
        np.array([18.99, 19.25, 1.5]),
        (0.0, 0.0),
        np.array([0.38, 0.41]),
        plan,
        World(FIELD, (), peers),
        LIMITS,
        stalled=2.1,
    )
    assert float(local.control[0]) == 0.0  # nothing lawful forward: it turns in place
    assert float(local.control[1]) > 0.0  # ... left, the short way


def test_a_robot_turning_in_place_to_its_way_out_turns_at_the_full_rate() -> None:
    # The bench's seed 8 with zones (r10 from 210.3 s, > 5 s stationary): on the east edge,
    # facing north-east, r04, r05 and r08 (all with the right of way) 2-2.5 m to the south,
    # west and north. The way out lay 1.1 rad to the left; measured at the horizon's end a
    # turn at 0.6 of the rate (0.48 rad/s) ended on it and beat the full rate: it turned
    # slower for 2 s while the way out moved on.
    peers = (
        _recorded_peer(
            "r04", [19.26, 0.94], [-0.04, -0.37],
            [[19.26, 1.02], [19.26, 1.0], [19.26, 0.96], [19.26, 0.92], [19.25, 0.89],
             [19.24, 0.85], [19.23, 0.81], [19.21, 0.78], [19.19, 0.75], [19.17, 0.72],
             [19.14, 0.69], [19.12, 0.66]],
        ),
        _recorded_peer(
            "r05", [17.15, 2.47], [0.01, -0.75],
            [[17.15, 2.62], [17.15, 2.55], [17.15, 2.47], [17.15, 2.4], [17.16, 2.32],
             [17.16, 2.25], [17.16, 2.17], [17.16, 2.1], [17.16, 2.02], [17.16, 1.95],
             [17.16, 1.87], [17.16, 1.8]],
        ),
        _recorded_peer(
            "r08", [19.23, 5.58], [0.07, -0.37],
            [[19.21, 5.66], [19.22, 5.62], [19.23, 5.58], [19.23, 5.55], [19.24, 5.51],
             [19.25, 5.47], [19.25, 5.43], [19.26, 5.4], [19.26, 5.36], [19.27, 5.32],
             [19.27, 5.29], [19.28, 5.25]],
        ),
    )  # fmt: skip
    plan = np.array(
        [[19.14, 3.13], [19.24, 3.25], [19.32, 3.38], [19.39, 3.51], [19.46, 3.64],
         [19.52, 3.78], [19.58, 3.91], [19.65, 4.05]]
    )  # fmt: skip
    local = plan_motion(
        "r10",
        np.array([19.04, 3.03, 0.78]),
        (0.0, 0.0),
        np.array([1.5, 0.8]),
        plan,
        World(FIELD, (), peers),
        LIMITS,
        stalled=0.9,
    )
    assert float(local.control[0]) == 0.0
    assert float(local.control[1]) == pytest.approx(LIMITS.turn_rate)


def test_a_robot_boxed_in_a_corner_turns_steadily_not_with_the_controller() -> None:
    # The bench's seed 1 with zones (r06 from 169.6 s, > 5 s stationary): in the south-west
    # corner facing north-north-west, r05 (its right of way) 1.7 m north, r11 1.4 m east
    # and r04 3 m east-south-east. Their pushes and the edges' cancel: the way out was zero,
    # the standing robot turned as the controller asked, and the controller's turn flipped
    # every tick (+-0.8 rad/s around its goal heading): it dithered on the spot for 0.8 s.
    # Boxed in, it turns steadily to the widest opening (north-east, between r11 and r05).
    peers = (
        _recorded_peer(
            "r04", [3.63, 0.49], [-0.37, 0.07],
            [[3.81, 0.49], [3.78, 0.49], [3.74, 0.48], [3.7, 0.48], [3.66, 0.49],
             [3.63, 0.49], [3.59, 0.5], [3.55, 0.51], [3.52, 0.53], [3.49, 0.54],
             [3.45, 0.56], [3.42, 0.59]],
        ),
        _recorded_peer(
            "r05", [0.68, 2.68], [0.16, -0.34],
            [[0.65, 2.83], [0.65, 2.79], [0.66, 2.75], [0.66, 2.72], [0.68, 2.68],
             [0.69, 2.65], [0.71, 2.61], [0.73, 2.58], [0.75, 2.55], [0.78, 2.53],
             [0.8, 2.5], [0.83, 2.48]],
        ),
        _recorded_peer(
            "r11", [2.08, 1.43], [-0.12, 0.74],
            [[2.18, 1.14], [2.17, 1.18], [2.15, 1.21], [2.14, 1.25], [2.13, 1.28],
             [2.12, 1.32], [2.11, 1.36], [2.11, 1.39], [2.11, 1.43], [2.12, 1.47],
             [2.13, 1.5], [2.14, 1.54]],
        ),
    )  # fmt: skip
    plan = np.array(
        [[0.66, 1.16], [0.59, 1.29], [0.54, 1.43], [0.49, 1.58], [0.45, 1.72],
         [0.41, 1.86], [0.37, 2.01], [0.33, 2.15]]
    )  # fmt: skip
    turns = []
    for controller_turn in (0.8, -0.8):  # what the controller asked at 173.4 s, 173.3 s
        local = plan_motion(
            "r06",
            np.array([0.73, 1.03, 2.0]),
            (0.0, 0.0),
            np.array([1.5, controller_turn]),
            plan,
            World(FIELD, (), peers),
            LIMITS,
            stalled=3.1,
        )
        assert float(local.control[0]) == 0.0  # nothing lawful forward: it turns in place
        turns.append(float(local.control[1]))
    assert turns == [-LIMITS.turn_rate] * 2  # right, to the north-east, both times


def test_boxed_in_the_way_out_is_the_widest_opening() -> None:
    from agents.way_out import BOXED_IN, escape_direction, widest_opening

    # The corner above: the edges push north-east, the peers south-west; what is left is
    # the middle of the opening between r11 (east) and r05 (north), not zero.
    peers = [(np.array([2.08, 1.43]), 1.1), (np.array([0.68, 2.68]), 1.1)]
    peers.append((np.array([3.63, 0.49]), 1.1))  # r04
    out = escape_direction(np.array([0.73, 1.03]), FIELD, 0.4, [], peers, 2.0)
    angle = math.atan2(out[1], out[0])
    assert math.hypot(*out) == pytest.approx(BOXED_IN)
    assert 0.4 < angle < 1.3  # between r11 (0.29 rad) and r05 (1.60 rad)
    # The opening between two edges is no opening: a corner alone leaves the quarter out.
    west, south = np.array([-1.0, 0.0]), np.array([0.0, -1.0])
    corner = widest_opening([west, south], [])
    assert corner == pytest.approx([math.cos(math.pi / 4), math.sin(math.pi / 4)], abs=0.05)
    assert np.all(widest_opening([west, -west], []) == 0.0)  # no direction open


def test_a_robot_standing_at_an_edge_turns_to_where_the_way_out_will_be() -> None:
    # The bench's seed 6 with zones (r09 from 181.5 s, 5.9 s stationary): by the north-west
    # corner facing north, r06 and r08 (right of way) 2.3-2.5 m east and south-east, r07
    # (right of way) 3.3 m south coming north. The way out from where they were lay south
    # (2.7 rad left, 3.6 right): it turned left, and as they moved the way out swung on to
    # the south-east and east, 3.8 rad of turning in all. From where they will be by the
    # time a turn is done, the way out lies south-east: the short turn is right.
    peers = (
        _recorded_peer(
            "r06", [2.99, 19.2], [-0.37, -0.04],
            [[2.99, 19.2], [2.95, 19.19], [2.91, 19.19], [2.87, 19.18], [2.84, 19.17],
             [2.8, 19.16], [2.77, 19.14], [2.73, 19.13], [2.7, 19.11], [2.67, 19.09],
             [2.64, 19.07], [2.6, 19.05]],
        ),
        _recorded_peer(
            "r07", [0.99, 15.53], [-0.41, 0.63],
            [[0.99, 15.53], [0.95, 15.6], [0.92, 15.66], [0.88, 15.73], [0.84, 15.79],
             [0.81, 15.86], [0.78, 15.93], [0.75, 16.0], [0.72, 16.06], [0.69, 16.13],
             [0.67, 16.21], [0.64, 16.28]],
        ),
        _recorded_peer(
            "r08", [2.47, 17.05], [-0.37, 0.06],
            [[2.47, 17.05], [2.43, 17.06], [2.39, 17.07], [2.36, 17.08], [2.32, 17.08],
             [2.28, 17.09], [2.25, 17.1], [2.21, 17.12], [2.18, 17.13], [2.14, 17.14],
             [2.11, 17.16], [2.07, 17.17]],
        ),
    )  # fmt: skip
    plan = np.array(
        [[0.65, 18.9], [0.6, 19.04], [0.57, 19.19], [0.55, 19.34], [0.53, 19.49],
         [0.51, 19.64], [0.5, 19.79], [0.5, 19.94]]
    )  # fmt: skip
    local = plan_motion(
        "r09",
        np.array([0.66, 18.86, 1.9]),
        (-0.12, 0.35),
        np.array([0.38, -0.21]),
        plan,
        World(FIELD, (), peers),
        LIMITS,
        stalled=0.6,
    )
    assert float(local.control[0]) == 0.0  # nothing lawful forward: it turns in place
    assert float(local.control[1]) < 0.0  # ... right


def test_the_right_of_way_keeps_clear_of_a_peer_going_on_past_its_shared_path() -> None:
    # The bench's seed 7 with zones at peer_prediction 10 (two rovers 0.675 m apart at
    # 4.9 s): r09 (right of way) heading south-east turning left, r11 4.7 m south-east
    # heading north-north-west turning right, both at 1.5 m/s and both held their turns
    # until 4.8 s. r11's shared path (12 points, 1.1 s, 0.4 s old) ends 0.7 s from now;
    # the guess along it held r11 at its last point for the rest of the 2 s horizon, and
    # r09 only keeps clear of r11's path and of where it would stop. So r09's full-speed
    # left turn (1.5 m/s, +0.8) was lawful, and it ran within 0.55 m of where r11 went.
    # Past its end the path goes on as its last step did: r09 slows and keeps clear.
    r11 = PeerMotion(
        "r11",
        (2.45, 4.73),
        (-0.786, 1.278),
        0.1,
        np.array(
            [[2.73, 4.38], [2.63, 4.49], [2.54, 4.61], [2.45, 4.73], [2.38, 4.86],
             [2.32, 5.0], [2.26, 5.14], [2.22, 5.28], [2.2, 5.43], [2.18, 5.58],
             [2.17, 5.73], [2.18, 5.88]]
        ),
        0.1,
        0.4,
    )  # fmt: skip
    plan = np.array(
        [[0.8, 9.16], [0.85, 9.02], [0.91, 8.89], [0.98, 8.76], [1.06, 8.63], [1.14, 8.5],
         [1.22, 8.37], [1.3, 8.25]]
    )  # fmt: skip
    local = plan_motion(
        "r09",
        np.array([0.76, 9.31, -1.341]),
        (0.342, -1.461),
        np.array([1.5, 0.8]),
        plan,
        World(FIELD, (), (r11,)),
        LIMITS,
        stalled=0.1,
    )
    # Where r11 really went: its turn (1.5 m/s, -0.8 rad/s) held from (2.38, 4.86, 2.042).
    model = Unicycle(speed=LIMITS.speed, turn_rate=LIMITS.turn_rate)
    state, went = np.array([2.38, 4.86, 2.042]), []
    for _ in range(len(local.path)):
        state = model.step(state, np.array([1.5, -0.8]), 0.1)
        went.append(state[:2])
    assert local.penetration == 0.0
    gaps = np.linalg.norm(local.path - np.array(went), axis=1)
    assert float(gaps.min()) >= LIMITS.separation + LIMITS.margin


def test_a_peer_goes_on_past_the_end_of_its_shared_path() -> None:
    # A path of 3 points (0.2 s) read over 0.5 s: past its end the peer goes on as its last
    # step did, not held at its last point (a stop nobody said it would make).
    path = np.array([[1.0, 1.0], [1.1, 1.0], [1.2, 1.0]])
    peer = PeerMotion("r02", (1.0, 1.0), (1.0, 0.0), 0.0, path, 0.1, 0.0)
    times = 0.1 * np.arange(1, 6, dtype=np.float64)
    ahead = predict_peer(peer, times)
    assert np.allclose(ahead[:, 0], [1.1, 1.2, 1.3, 1.4, 1.5])
    assert np.allclose(ahead[:, 1], 1.0)
    from agents.peer_motion import guesses_all

    pool = guesses_all([peer], times, 1.2)  # rows: braking, held, along the path
    assert np.allclose(pool[:, 2].T, ahead)


def test_a_robot_with_no_lawful_move_brakes_rather_than_holding_full_speed() -> None:
    # The bench's seed 8 with zones at peer_prediction 10 (r03 and r10 0.934 m apart at
    # 11.5 s): r10 (yields to r03) and r03 both stood 1.55 m apart by the south edge and
    # both set off at 10.9 s, each lawful against the other standing still; 0.2 s later
    # they were 1.14 m apart and nothing was lawful for r10. It kept its full-speed left
    # turn (1.5 m/s, +0.8), the least-breaking choice against guesses that had already
    # failed, and ran past r03 (which stopped at once) to 0.934 m. It brakes instead.
    r03 = PeerMotion(
        "r03",
        (17.95, 1.09),
        (-0.959, 0.589),
        0.1,
        np.array([[18.05, 1.04]] * 12),
        0.1,
        0.3,
    )
    plan = np.array(
        [[16.81, 1.19], [16.89, 1.31], [16.97, 1.44], [17.03, 1.58], [17.08, 1.72],
         [17.13, 1.86], [17.17, 2.01], [17.22, 2.15]]
    )  # fmt: skip
    local = plan_motion(
        "r10",
        np.array([16.72, 1.07, 0.87]),
        (0.967, 1.146),
        np.array([1.5, 0.8]),
        plan,
        World(FIELD, (), (r03,)),
        LIMITS,
        stalled=0.1,
    )
    assert local.penetration > 0.0  # nothing lawful
    assert local.control[0] <= 0.25 * LIMITS.speed + 1e-9
    steps = np.linalg.norm(np.diff(local.path, axis=0), axis=1)
    assert steps[-1] < 0.5 * steps[0]  # it slows down along the rollout
