"""The core's local planning: how long a robot counts as stalled, and the peers' book."""

from __future__ import annotations

import numpy as np
import pytest
from core_inputs import settings

from agents.dynamics import make_dynamics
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
