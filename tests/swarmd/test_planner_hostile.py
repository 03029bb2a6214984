"""The local planner holds separation, the field and the zones under HOSTILE controllers.

Closed loop through the in-process swarm (the daemons' own cores and local planners, their
states and intended paths over the simulated network: 50 ms delay, 5 % loss, a path every
0.6 s) with every robot's controller replaced by an adversary: one that steers at its
nearest peer at full speed, one that drives random full-speed arcs held for 1-3 s (the
shape of the gain-10 controller's bang-bang turns that broke separation on the ground
bench, #16), one that steers at where its nearest peer will be. What the planner must
guarantee whatever the plan: no two centres closer than `min_separation_m`, no centre
outside the field, no body in a zone.

Assumption (the planner's, stated): EVERY robot runs the planner, with the same rules
(right of way to the smaller id, the same limits). A peer that ignores them (drives at us
and never yields) can always hit a robot slower than itself; nothing here claims otherwise.

Tolerance: 0.02 m on the separation. The planner checks its rollouts every 0.1 s at the
rollout's points; between two ticks two robots closing at up to 2 x 1.5 m/s on curved arcs
pass points the check did not sample, and the samples here are the same 0.1 s grid, so
what a real breach looks like (0.675 m on the bench) is far beyond it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from agents.control import ControlOutput
from agents.local_planner import polygon_signed_distance
from swarmd.core import AgentCore
from tools.bench.ground import TURN_RATE, unicycle_scenario
from tools.sim.inprocess import InProcessSwarm

FIELD_M = 10.0
SPEED_MPS = 1.5
SEPARATION_M = 1.0
RADIUS_M = 0.3
TOLERANCE_M = 0.02
ZONE_M = ((4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0))


class Hostile:
    """A controller that ignores the others' safety: `mode` chase, arcs or intercept. Reads
    the peers' shared states from its own core's planner book (what a robot knows)."""

    def __init__(self, core: AgentCore, mode: str, seed: int) -> None:
        self.core, self.mode = core, mode
        self.rng = np.random.default_rng(seed)
        self.seed = seed // 100  # the run's seed: every robot rallies to the same points
        self.held = np.array([SPEED_MPS / FIELD_M, 0.0])
        self.hold_left = 0
        self.now = 0.0

    def reset(self) -> None:
        self.hold_left = 0

    def _aim(self, state: np.ndarray, ahead_s: float) -> np.ndarray:
        peers = self.core.planning.motion.peers(self.now)
        speed = SPEED_MPS / FIELD_M
        if not peers:
            return np.array([speed, 0.0])
        here = state[:2]

        def where(p: Any) -> np.ndarray:
            return np.asarray(p.position) + (p.age + ahead_s) * np.asarray(p.velocity)

        target = min((where(p) for p in peers), key=lambda q: float(np.linalg.norm(q - here)))
        d = target - here
        error = math.atan2(d[1], d[0]) - float(state[2])
        error = math.atan2(math.sin(error), math.cos(error))
        return np.array([speed, float(np.clip(3.0 * error, -TURN_RATE, TURN_RATE))])

    def step(self, state: np.ndarray, *_: Any, **__: Any) -> ControlOutput:
        self.now += 0.1
        if self.mode == "rally":
            # Every robot at full speed to one shared point that jumps every 3 s (what two
            # controllers sent to one deficit do): arcs converging from every side.
            slot = int(self.now / 3.0 + 1e-9)
            point = np.random.default_rng(self.seed * 1000 + slot).uniform(0.2, 0.8, 2)
            d = point - state[:2]
            error = math.atan2(d[1], d[0]) - float(state[2])
            error = math.atan2(math.sin(error), math.cos(error))
            turn = float(np.clip(3.0 * error, -TURN_RATE, TURN_RATE))
            control = np.array([SPEED_MPS / FIELD_M, turn])
        elif self.mode == "chase":
            control = self._aim(state, 0.0)
        elif self.mode == "intercept":
            control = self._aim(state, 1.5)
        else:
            if self.hold_left <= 0:
                turn = float(self.rng.choice([-TURN_RATE, 0.0, TURN_RATE]))
                self.held = np.array([SPEED_MPS / FIELD_M, turn])
                self.hold_left = int(self.rng.integers(10, 31))
            self.hold_left -= 1
            control = self.held
        dynamics = self.core.settings.dynamics
        plan, s = [], np.asarray(state, dtype=np.float64)
        for _step in range(8):
            s = dynamics.step(s, control, 0.1)
            plan.append(s)
        return ControlOutput(control.copy(), np.array(plan), np.tile(control, (8, 1)))


def _run(mode: str, seed: int, count: int, seconds: float) -> dict[str, float]:
    scale = 1.0 / FIELD_M
    rng = np.random.default_rng(seed)
    zone = np.array(ZONE_M)
    starts: list[np.ndarray] = []
    while len(starts) < count:
        p = rng.uniform(1.0, FIELD_M - 1.0, 2)
        if any(np.linalg.norm(p - q) < 2.0 * SEPARATION_M for q in starts):
            continue
        if polygon_signed_distance(p[None], zone)[0] < 1.0:
            continue
        starts.append(p)
    headings = [float(rng.uniform(-math.pi, math.pi)) for _ in starts]
    scenario = unicycle_scenario("hostile", seed, seconds, FIELD_M, SPEED_MPS, starts, headings)
    zones_units = (tuple((x * scale, y * scale) for x, y in ZONE_M),)
    swarm = InProcessSwarm(
        scenario,
        overrides={
            "local_planner": True,
            "min_separation_m": SEPARATION_M,
            "robot_radius_m": RADIUS_M,
            "no_go_zones": zones_units,
        },
    )
    for index, core in enumerate(swarm.cores.values()):
        core.controller = Hostile(core, mode, seed * 100 + index)
    record = swarm.run()
    tracks = np.stack(
        [t[:, 1:3] / scale for _, t in sorted(record.trajectories().items())]
    )  # (N, T, 2) metres
    gaps = np.linalg.norm(tracks[:, None] - tracks[None, :], axis=-1)
    upper = np.triu_indices(count, 1)
    flat = tracks.reshape(-1, 2)
    return {
        "closest": float(gaps[upper[0], upper[1]].min()),
        "outside": float(np.count_nonzero((flat < 0.0) | (flat > FIELD_M))),
        "in_zone": float(np.count_nonzero(polygon_signed_distance(flat, zone) < RADIUS_M)),
    }


@pytest.mark.parametrize(
    ("mode", "seed"),
    [("chase", 1), ("arcs", 1), ("arcs", 2), ("intercept", 1), ("rally", 1), ("rally", 4)],
)
def test_hostile_controllers_never_break_separation_edges_or_zones(mode: str, seed: int) -> None:
    out = _run(mode, seed, count=6, seconds=12.0)
    assert out["closest"] >= SEPARATION_M - TOLERANCE_M, out
    assert out["outside"] == 0, out
    assert out["in_zone"] == 0, out


def test_the_ground_bench_seed_7_with_zones_keeps_separation_at_peer_prediction_10() -> None:
    # The run that broke separation (#16): `swarmctl bench ground` seed 7 with zones, the
    # unicycle's peer_prediction 10, r09 and r11 0.675 m apart at 4.9 s (13 samples under
    # 1.0 m from 4.4 s). Its first 6 s, deterministic: on the planner that held a peer at
    # the end of its shared path, close pairs 13, min 0.675 m; past its end: 0, 1.436 m.
    from tools.bench.ground import ground_run

    result = ground_run((7, True, 12, 6.0, 1.5))
    assert result.close_pairs == 0, result
    assert result.min_distance_m >= SEPARATION_M, result
    assert result.outside == 0 and result.body_zone_entries == 0, result


def test_the_ground_bench_seed_8_with_zones_keeps_separation_at_peer_prediction_10() -> None:
    # `swarmctl bench ground` seed 8 with zones: r03 and r10 set off at once from 1.55 m
    # apart, each lawful against the other standing; with nothing lawful r10 held 1.5 m/s
    # and came within 0.934 m of r03 at 11.5 s (8 samples under 1.0 m from 11.3 s). Its
    # first 12 s, deterministic: on that planner close pairs 8, min 0.934 m; braking when
    # nothing is lawful: 0, 1.117 m.
    from tools.bench.ground import ground_run

    result = ground_run((8, True, 12, 12.0, 1.5))
    assert result.close_pairs == 0, result
    assert result.min_distance_m >= SEPARATION_M, result
    assert result.outside == 0 and result.body_zone_entries == 0, result
