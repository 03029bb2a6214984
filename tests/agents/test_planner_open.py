"""The planner's shortcut in the open answers what `plan_motion` answers, or nothing.

Thousands of random worlds, free and nearly free (peers around, some within the planner's
reach, zones near and far, the edges close), with the stall and escape states: whenever
`plan_in_the_open` answers, its answer is `plan_motion`'s bit for bit. If `plan_motion`'s
behaviour changes in what the shortcut covers, this fails.
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest
from planner_reference import reference_plan_motion

from agents.local_planner import LocalPlan, PeerMotion, PlannerLimits, World, plan_motion
from agents.planner_open import plan_in_the_open, zone_boxes

STALLS = (0.0, 0.4, 0.99, 1.0, 1.3, 2.0, 6.0)


def _random_world(
    rng: np.random.Generator, crowd: float, with_discs: bool = False
) -> tuple[tuple, dict]:
    scale = float(rng.choice([1.0, 1.0, 2.5]))
    lengths = (scale, scale * float(rng.choice([1.0, 0.6])))
    speed = float(rng.uniform(0.02, 0.12))
    limits = PlannerLimits(
        speed=speed,
        turn_rate=float(rng.uniform(0.8, 3.0)),
        decel=float(rng.choice([0.06, 0.2, 1e9])),
        radius=float(rng.choice([0.0, 0.015])),
        separation=float(rng.choice([0.0, 0.05])),
        margin=float(rng.choice([0.0, 0.005])),
        yield_margin=float(rng.choice([0.0, 0.015])),
        skid_steer=bool(rng.random() < 0.3),
        horizon=float(rng.choice([1.0, 2.0, 1.96])),
        dt=0.1,
    )
    edge = 0.02 if rng.random() < 0.3 else 0.2
    x = float(rng.uniform(edge, lengths[0] - edge))
    y = float(rng.uniform(edge, lengths[1] - edge))
    heading = float(rng.uniform(-math.pi, math.pi))
    state = np.array([x, y, heading])
    forward = float(rng.uniform(-0.3, 1.3)) * speed
    velocity = (forward * math.cos(heading), forward * math.sin(heading))
    desired = np.array([rng.uniform(-0.5, 1.5) * speed, rng.uniform(-1.5, 1.5)])
    plan = np.cumsum(rng.normal(0.0, 0.3 * speed * 0.1, (20, 2)), axis=0) + state[:2]
    peers = []
    for index in range(int(rng.integers(0, 12))):
        distance = float(rng.uniform(0.05, 1.0 / max(crowd, 1e-3)))
        angle = float(rng.uniform(-math.pi, math.pi))
        position = (x + distance * math.cos(angle), y + distance * math.sin(angle))
        peer_heading = float(rng.uniform(-math.pi, math.pi))
        peer_speed = float(rng.choice([0.0, rng.uniform(0.0, 1.2) * speed]))
        path = None
        if rng.random() < 0.7:
            points = int(rng.choice([2, 8, 24]))
            start = np.array(position)
            step = peer_speed * 0.1 * np.array([math.cos(peer_heading), math.sin(peer_heading)])
            path = start + np.arange(points)[:, None] * step + rng.normal(0, 0.002, (points, 2))
        peers.append(
            PeerMotion(
                agent=f"r{int(rng.integers(0, 30)):02d}{index}",
                position=position,
                velocity=(peer_speed * math.cos(peer_heading), peer_speed * math.sin(peer_heading)),
                age=float(rng.choice([0.0, rng.uniform(0.0, 0.6)])),
                path=path,
                path_dt=float(rng.choice([0.1, 0.1, 0.2])),
                path_age=float(rng.choice([0.0, rng.uniform(0.0, 3.0)])),
            )
        )
    zones = []
    for _ in range(int(rng.choice([0, 0, 0, 1, 2]))):
        cx, cy = rng.uniform(0.0, lengths[0]), rng.uniform(0.0, lengths[1])
        half = float(rng.uniform(0.02, 0.1))
        zones.append(np.array([[cx - half, cy - half], [cx + half, cy - half], [cx, cy + half]]))
    discs = np.empty((0, 3))
    if with_discs:  # drawn last: the worlds without them stay the ones they were
        count = int(rng.choice([0, 1, 3, 12]))
        discs = np.column_stack(
            [
                rng.uniform(0.0, lengths[0], count),
                rng.uniform(0.0, lengths[1], count),
                rng.uniform(0.01, 0.15, count),
            ]
        )
    world = World(lengths, tuple(zones), tuple(sorted(peers, key=lambda p: p.agent)), discs)
    min_speed = float(rng.choice([0.0, -0.03]))
    stalled = float(rng.choice(STALLS))
    args = ("r05", state, velocity, desired, plan, world, limits, min_speed, stalled)
    return args, {"boxes": zone_boxes(world.zones)}


def _same(a: LocalPlan, b: LocalPlan) -> bool:
    return (
        np.array_equal(a.control, b.control)
        and a.control.tobytes() == b.control.tobytes()
        and a.path.tobytes() == b.path.tobytes()
        and a.path.shape == b.path.shape
        and a.intervened == b.intervened
        and a.penetration == b.penetration
        and a.yielded == b.yielded
    )


@pytest.mark.parametrize("with_discs", [False, True])
@pytest.mark.parametrize("crowd", [0.5, 2.0, 5.0])
def test_the_shortcut_answers_what_plan_motion_answers(crowd: float, with_discs: bool) -> None:
    rng = np.random.default_rng(int(crowd * 10) + 1000 * with_discs)
    answered = yielded = stalled = moved = beside_discs = 0
    worlds = 1500
    for _ in range(worlds):
        args, extra = _random_world(rng, crowd, with_discs)
        fast = plan_in_the_open(*args, **extra)
        full = plan_motion(*args)
        if fast is None:
            continue
        assert _same(fast, full), (args, fast, full)
        answered += 1
        yielded += bool(fast.yielded)
        stalled += args[-1] > 1.0
        moved += fast.intervened
        beside_discs += len(args[5].discs) > 0
    # Not a test that cannot fail: the shortcut answers often, in every kind of state.
    assert answered >= worlds // 10
    assert yielded > 0 and stalled > 0 and moved > 0
    assert beside_discs > 0 or not with_discs


def test_the_shortcut_needs_no_boxes_and_declines_what_it_does_not_cover() -> None:
    rng = np.random.default_rng(7)
    args, _ = _random_world(rng, 0.5)
    holonomic = (args[0], args[1][:2], *args[2:])
    assert plan_in_the_open(*holonomic) is None
    nan = (args[0], args[1], args[2], np.array([math.nan, 0.0]), *args[4:])
    assert plan_in_the_open(*nan) is None
    # What `plan_motion` refuses, the shortcut does not answer.
    flat = (*args[:4], np.zeros((4, 3)), *args[5:])
    with pytest.raises(ValueError, match="plan must have shape"):
        plan_motion(*flat)
    assert plan_in_the_open(*flat) is None
    for _ in range(200):
        args, extra = _random_world(rng, 0.5)
        with_boxes = plan_in_the_open(*args, **extra)
        without = plan_in_the_open(*args)
        assert (with_boxes is None) == (without is None)
        if with_boxes is not None and without is not None:
            assert _same(with_boxes, without)


# -- the faster plan_motion against round 5's (a frozen copy: tests/planner_reference.py) ----

_BUS_CALLS = Path(__file__).with_name("planner_bus_calls.json.gz")
"""Planner calls captured on the bus bench (16 daemons) and on a ground run with zones
(notes/h-tick/planner_fixture.py): the arguments only; the reference gives the answers."""


def _holonomic(args: tuple) -> tuple:
    agent, state, velocity, desired, *rest = args
    return (agent, state[:2], velocity, np.array([desired[0], desired[1] * 0.02]), *rest)


def _bus_calls() -> list[tuple]:
    with gzip.open(_BUS_CALLS, "rt") as file:
        rows = json.load(file)
    calls = []
    for row in rows:
        peers = tuple(
            PeerMotion(
                agent=p["agent"],
                position=tuple(p["position"]),
                velocity=tuple(p["velocity"]),
                age=p["age"],
                path=None if p["path"] is None else np.array(p["path"]),
                path_dt=p["path_dt"],
                path_age=p["path_age"],
            )
            for p in row["peers"]
        )
        zones = tuple(np.array(z) for z in row["zones"])
        world = World(tuple(row["lengths"]), zones, peers)
        calls.append(
            (
                row["agent"],
                np.array(row["state"]),
                tuple(row["velocity"]),
                np.array(row["desired"]),
                np.array(row["plan"]),
                world,
                PlannerLimits(**row["limits"]),
                row["min_speed"],
                row["stalled"],
            )
        )
    return calls


@pytest.mark.parametrize("crowd", [0.5, 2.0, 5.0])
def test_plan_motion_answers_what_round_5_answered(crowd: float) -> None:
    rng = np.random.default_rng(100 + int(crowd * 10))
    kinds: dict[str, int] = {"clear": 0, "moved": 0, "unlawful": 0, "holonomic": 0}
    for index in range(1500):
        args, _ = _random_world(rng, crowd)
        if index % 5 == 4:
            args = _holonomic(args)
            kinds["holonomic"] += 1
        new, old = plan_motion(*args), reference_plan_motion(*args)
        assert _same(new, old), (args, new, old)
        kinds["moved"] += new.intervened
        kinds["clear"] += not new.intervened
        kinds["unlawful"] += new.penetration > 0.0
    # Every branch of the choice is taken (a test that can fail).
    assert min(kinds.values()) > 0, kinds


def test_plan_motion_answers_what_round_5_answered_on_the_bus() -> None:
    calls = _bus_calls()
    zoned = moved = 0
    for args in calls:
        new, old = plan_motion(*args), reference_plan_motion(*args)
        assert _same(new, old), (args, new, old)
        zoned += bool(args[5].zones)
        moved += new.intervened
    assert len(calls) > 300 and zoned > 100 and moved > 100
