"""The core's local planning: how long a robot counts as stalled, and the peers' book."""

from __future__ import annotations

import numpy as np
import pytest
from core_inputs import settings

from agents.dynamics import make_dynamics
from agents.local_planner import PeerMotion, PlannerLimits, World, plan_motion
from swarmd.local_planning import STALL_RADIUS_M, LocalPlanning, PeerMotionBook


def test_a_robot_that_inches_in_a_corner_stays_stalled() -> None:
    # The bench's corner jam (seed 4 with zones, r04 in the north-west corner from 188.8 s):
    # boxed in by the walls and a peer with the right of way, the robot turned in place,
    # inched 0.11 m at 192.3 s and turned again; with a 0.1 m stall radius the inch
    # restarted its stall count (2.8 s -> 0.4 s), the push that gets it out (after 1 s,
    # full after 2.5 s) fell away, and it stood for more than 5 s. Inching within the
    # bench's own 0.25 m is still stalled.
    planning = LocalPlanning(settings(dynamics=make_dynamics("unicycle", speed=0.075)))
    scale = planning.settings.workspace.scale  # units per metre
    # r04's recorded positions (m), every 0.5 s from 188.8 s.
    track = [
        (0.77, 18.74), (0.72, 18.88), (0.72, 18.92), (0.72, 18.92), (0.74, 18.95),
        (0.74, 18.95), (0.74, 18.95), (0.81, 18.94), (0.85, 18.93), (0.85, 18.93),
        (0.85, 18.93), (0.85, 18.93),
    ]  # fmt: skip
    counts = [
        planning.stalled_for((x * scale, y * scale), 188.8 + 0.5 * tick)
        for tick, (x, y) in enumerate(track)
    ]
    assert counts[-1] == pytest.approx(5.5)  # 5.5 s of standing, not a fresh start at 192.8 s
    # Driving off does count as moving.
    away = ((0.77 + 2.0 * STALL_RADIUS_M) * scale, 18.74 * scale)
    assert planning.stalled_for(away, 194.8) == 0.0


def _recorded_peer(agent: str, position: list[float], path: list[list[float]]) -> PeerMotion:
    velocity = (10.0 * (path[4][0] - path[3][0]), 10.0 * (path[4][1] - path[3][1]))
    return PeerMotion(agent, (position[0], position[1]), velocity, 0.1, np.array(path), 0.1, 0.3)


def test_a_robot_creeping_out_of_a_jam_stays_stalled_and_keeps_moving() -> None:
    # The bench's seed 0 without zones (r04 from 175.4 s, 5.8 s stationary): at the west
    # edge, r01 and r03 (both with the right of way) 1.5-2 m to the south and north. It
    # stood turning in place for 3 s, then crept south-east with its yield margin gone
    # (stalled > 2.5 s), and at 179.8 s it was 0.25 m from the point its stall count was
    # anchored at: the count restarted at 0, the yield margin came back, only standing was
    # lawful again and it turned in place for another second. From 175.4 s it had never
    # been more than 0.25 m from where it stood: it still counts as stalled, and moves on.
    planning = LocalPlanning(settings(dynamics=make_dynamics("unicycle", speed=0.075)))
    scale = planning.settings.workspace.scale  # units per metre
    # r04's recorded positions (m), every 0.1 s from 175.1 s to 179.8 s.
    track = [
        (1.02, 16.95), (1.0, 16.98), (0.98, 17.01), (0.96, 17.04), (0.94, 17.07), (0.92, 17.1),
        (0.89, 17.13), (0.87, 17.16), (0.87, 17.16), *[(0.85, 17.19)] * 16, (0.81, 17.18),
        (0.81, 17.18), *[(0.78, 17.16)] * 13, (0.78, 17.12), (0.78, 17.12), (0.78, 17.09),
        (0.79, 17.05), (0.8, 17.01), (0.81, 16.98), (0.83, 16.94), (0.85, 16.91),
    ]  # fmt: skip
    counts = [
        planning.stalled_for((x * scale, y * scale), 175.1 + 0.1 * tick)
        for tick, (x, y) in enumerate(track)
    ]
    assert counts[-1] >= 4.0  # the old count: 0.0
    peers = (
        _recorded_peer(
            "r01", [1.14, 15.49],
            [[1.25, 15.49], [1.21, 15.49], [1.18, 15.49], [1.14, 15.49], [1.1, 15.48],
             [1.07, 15.47], [1.03, 15.46], [0.99, 15.45], [0.96, 15.43], [0.93, 15.41],
             [0.9, 15.39], [0.87, 15.36]],
        ),
        _recorded_peer("r03", [1.0, 19.13], [[1.01, 19.1]] * 12),
        _recorded_peer(
            "r05", [3.34, 17.23],
            [[3.46, 17.23], [3.42, 17.23], [3.38, 17.23], [3.34, 17.23], [3.31, 17.23],
             [3.27, 17.23], [3.23, 17.22], [3.19, 17.21], [3.16, 17.21], [3.12, 17.19],
             [3.09, 17.18], [3.05, 17.17]],
        ),
        _recorded_peer(
            "r07", [3.54, 19.14],
            [[3.66, 19.12], [3.62, 19.13], [3.58, 19.13], [3.54, 19.14], [3.51, 19.14],
             [3.47, 19.14], [3.43, 19.15], [3.39, 19.15], [3.36, 19.16], [3.32, 19.16],
             [3.28, 19.17], [3.25, 19.17]],
        ),
    )  # fmt: skip
    plan = np.array(
        [[0.92, 16.78], [0.99, 16.64], [1.04, 16.51], [1.1, 16.37], [1.15, 16.23],
         [1.2, 16.08], [1.25, 15.94], [1.3, 15.8]]
    )  # fmt: skip
    limits = PlannerLimits(
        speed=1.5, turn_rate=0.8, decel=1.2, radius=0.3, separation=1.0, margin=0.1,
        yield_margin=0.3,
    )  # fmt: skip
    local = plan_motion(
        "r04",
        np.array([0.85, 16.91, -1.02]),
        (0.2, -0.32),
        np.array([1.5, -0.8]),
        plan,
        World((20.0, 20.0), (), peers),
        limits,
        stalled=counts[-1],
    )
    assert float(local.control[0]) > 0.0  # creeps on (with the old count: stood, turning)
    assert local.penetration == 0.0


def test_the_book_drops_old_peers_and_reports_their_age() -> None:
    book = PeerMotionBook("a1", timeout=3.0)
    book.note_state("a2", (0.2, 0.3), 0.0, 0.05, now=1.0)
    book.note_path("a2", np.array([[0.2, 0.3], [0.21, 0.3]]), 0.1, now=1.0)
    (peer,) = book.peers(1.5)
    assert peer.agent == "a2" and peer.age == 0.5 and peer.path_age == 0.5
    assert peer.path is not None and peer.path.shape == (2, 2)
    assert book.peers(4.5) == ()


def test_the_shortcut_changes_only_the_cost() -> None:
    # Two planners fed the same ticks, one never trying the shortcut in the open: the same
    # plans bit for bit, and the shortcut answered on most of the open ticks.
    import swarmd.local_planning as local_planning

    both = [LocalPlanning(settings(dynamics=make_dynamics("unicycle", speed=0.075)), True)]
    both.append(LocalPlanning(both[0].settings))
    answered = asked = 0
    original = local_planning.plan_in_the_open

    def counted(*args, **kwargs):  # type: ignore[no-untyped-def]
        nonlocal answered, asked
        out = original(*args, **kwargs)
        answered += out is not None
        asked += 1
        return out

    rng = np.random.default_rng(3)
    zone = np.array([[0.6, 0.6], [0.7, 0.6], [0.65, 0.7]])
    state = np.array([0.3, 0.3, 0.4])
    for tick in range(120):
        now = 0.1 * tick
        for planning in both:
            planning.motion.note_state("a0", (0.3 + 0.002 * tick, 0.45), -0.3, 0.03, now)
        control = np.array([0.075 * rng.uniform(0.3, 1.2), rng.uniform(-1.0, 1.0)])
        plan = state[:2] + np.cumsum(np.full((20, 2), 0.005), axis=0)
        zones = (zone,) if tick > 60 else ()
        velocity = (0.05 * np.cos(state[2]), 0.05 * np.sin(state[2]))
        local_planning.plan_in_the_open = counted
        try:
            fast = both[0].plan(state, velocity, control, plan, zones, now)
        finally:
            local_planning.plan_in_the_open = original
        full = both[1].plan(state, velocity, control, plan, zones, now)
        assert fast is not None and full is not None
        assert fast.control.tobytes() == full.control.tobytes()
        assert fast.path.tobytes() == full.path.tobytes()
        assert (fast.intervened, fast.penetration, fast.yielded) == (
            full.intervened,
            full.penetration,
            full.yielded,
        )
        state = np.array([*fast.path[0], state[2] + 0.1 * float(fast.control[1])])
    assert both[0].interventions == both[1].interventions > 0
    assert answered >= 30
    # Off by default: the plain planner never asks the shortcut.
    local_planning.plan_in_the_open = counted
    try:
        asked = 0
        both[1].plan(state, velocity, control, plan, (), 13.0)
    finally:
        local_planning.plan_in_the_open = original
    assert asked == 0
