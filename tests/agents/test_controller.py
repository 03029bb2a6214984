"""agents.controller: walls, coverage, determinism, chatter, speed, EE/DD, bad arguments."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from agents.basis import CosineBasis, FloatArray, ergodic_metric
from agents.controller import Controller, ControlOutput, ErgodicController, SMCController
from agents.dynamics import DoubleIntegrator, Dynamics, SingleIntegrator, Unicycle
from agents.stats import TimeAverage, combine
from agents.targets import ee_dd_target, uniform_target

DT = 0.1
BASIS = CosineBasis(10)
UNIFORM = uniform_target().coefficients(BASIS)
EE_DD = ee_dd_target().coefficients(BASIS)
EE_CENTRE = (0.7, 0.3)
DD_CENTRE = (0.3, 0.7)
SIGMA = 0.1  # the targets' Sigma = diag(0.01, 0.01)

MODELS: list[Dynamics] = [SingleIntegrator(), DoubleIntegrator(), Unicycle()]
IDS = [m.name for m in MODELS]


@dataclass
class Run:
    positions: FloatArray  # (ticks + 1, agents, 2), before any clamping
    controls: FloatArray  # (ticks, agents, m)
    metrics: list[float]  # swarm metric after each tick
    outputs: list[ControlOutput]  # agent 0's


def simulate(
    make: Callable[[], Controller],
    model: Dynamics,
    phik: FloatArray,
    starts: list[tuple[float, float, float]],
    ticks: int,
) -> Run:
    """Exact all-to-all sharing; the plant does not clamp, so any exit shows."""
    controllers = [make() for _ in starts]
    states = [model.state_from((x, y), (0.0, 0.0), heading) for x, y, heading in starts]
    stats = [TimeAverage(BASIS) for _ in starts]
    for stat, state in zip(stats, states, strict=True):
        stat.start(model.position(state)[0])
    positions = [np.array([model.position(s)[0] for s in states])]
    controls, metrics, outputs = [], [], []
    for _ in range(ticks):
        parts = [(s.coefficients(), s.weight) for s in stats]
        ck, weight = combine(parts)
        row = []
        for i, controller in enumerate(controllers):
            out = controller.step(
                states[i], parts[i][0], parts[i][1], ck, weight, len(starts), phik
            )
            if i == 0:
                outputs.append(out)
            row.append(out.control)
            states[i] = model.step(states[i], out.control, DT)
        for stat, state in zip(stats, states, strict=True):
            stat.add(np.clip(model.position(state)[0], 0.0, 1.0), DT)
        positions.append(np.array([model.position(s)[0] for s in states]))
        controls.append(np.array(row))
        ck, _ = combine((s.coefficients(), s.weight) for s in stats)
        metrics.append(ergodic_metric(BASIS, ck, phik))
    return Run(np.array(positions), np.array(controls), metrics, outputs)


def ergodic(model: Dynamics, **options: float) -> Callable[[], Controller]:
    return lambda: ErgodicController(BASIS, model, DT, **options)


def smc(model: Dynamics) -> Callable[[], Controller]:
    return lambda: SMCController(BASIS, model, DT)


def reversal_fraction(controls: FloatArray) -> float:
    """Fraction of ticks whose applied planar direction turns by more than 150 degrees."""
    flips = 0
    total = 0
    for agent in range(controls.shape[1]):
        u = controls[:, agent, :]
        norms = np.linalg.norm(u, axis=1)
        d = u / norms[:, None]
        cosines = np.sum(d[1:] * d[:-1], axis=1)
        flips += int(np.sum(cosines < math.cos(math.radians(150.0))))
        total += len(cosines)
    return flips / total


CORNER_STARTS = [
    (0.0, 0.0, math.pi * 1.25),
    (1.0, 1.0, 0.25 * math.pi),
    (0.02, 0.5, math.pi),
    (0.5, 0.99, 0.5 * math.pi),
]


@pytest.mark.parametrize("model", MODELS, ids=IDS)
@pytest.mark.parametrize("law", ["ergodic", "smc"])
def test_agents_stay_inside_the_workspace(model: Dynamics, law: str) -> None:
    make = ergodic(model) if law == "ergodic" else smc(model)
    for phik in (UNIFORM, EE_DD):
        run = simulate(make, model, phik, CORNER_STARTS, 300)
        assert run.positions.min() >= -1e-9
        assert run.positions.max() <= 1.0 + 1e-9


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_isolated_agent_drives_the_metric_down(model: Dynamics) -> None:
    run = simulate(ergodic(model), model, UNIFORM, [(0.2, 0.3, 0.0)], 300)
    at_1s, at_30s = run.metrics[9], run.metrics[-1]
    parked = ergodic_metric(BASIS, BASIS.values(np.array([[0.2, 0.3]]))[0], UNIFORM)
    assert at_30s < 0.1 * at_1s
    assert at_30s < 0.01 * parked


def test_single_integrator_matches_smc_or_better_alone() -> None:
    # A loose guard on quality: mean log metric over the second half, 3 starts, vs SMC.
    model = SingleIntegrator()
    ours, base = [], []
    for start in [(0.2, 0.3, 0.0), (0.8, 0.6, 0.0), (0.5, 0.1, 0.0)]:
        ours.append(
            np.mean(np.log(simulate(ergodic(model), model, UNIFORM, [start], 300).metrics[150:]))
        )
        base.append(
            np.mean(np.log(simulate(smc(model), model, UNIFORM, [start], 300).metrics[150:]))
        )
    assert np.mean(ours) < np.mean(base) + math.log(1.5)


def test_swarm_of_six_beats_smc_on_uniform() -> None:
    # The effect the peers' prediction brings is large (~0.4x at N = 6 over many seeds), so
    # two short runs already show it; the time-averaged log metric damps the chaos.
    model = SingleIntegrator()
    rng = np.random.default_rng(11)
    log_ratio = []
    for _ in range(2):
        starts = [(float(x), float(y), 0.0) for x, y in rng.uniform(0, 1, size=(6, 2))]
        ours = simulate(ergodic(model), model, UNIFORM, starts, 400).metrics[200:]
        base = simulate(smc(model), model, UNIFORM, starts, 400).metrics[200:]
        log_ratio.append(np.mean(np.log(ours)) - np.mean(np.log(base)))
    assert math.exp(np.mean(log_ratio)) < 0.8


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_deterministic_bit_identical(model: Dynamics) -> None:
    starts = [(0.3, 0.4, 0.5), (0.7, 0.2, 2.0), (0.5, 0.9, -1.0)]
    first = simulate(ergodic(model), model, EE_DD, starts, 200)
    second = simulate(ergodic(model), model, EE_DD, starts, 200)
    assert np.array_equal(first.controls, second.controls)
    for a, b in zip(first.outputs, second.outputs, strict=True):
        assert np.array_equal(a.plan, b.plan)
        assert np.array_equal(a.plan_controls, b.plan_controls)


def test_reset_equals_fresh() -> None:
    model = SingleIntegrator()
    controller = ErgodicController(BASIS, model, DT)
    state = np.array([0.4, 0.6])
    ck = BASIS.values(state[None, :])[0]
    first = controller.step(state, ck, 1.0, ck, 3.0, 3, UNIFORM)
    for _ in range(5):
        controller.step(state, ck, 1.0, ck, 3.0, 3, UNIFORM)
    controller.reset()
    again = controller.step(state, ck, 1.0, ck, 3.0, 3, UNIFORM)
    assert np.array_equal(first.control, again.control)
    assert np.array_equal(first.plan, again.plan)


@pytest.mark.parametrize("phik", [UNIFORM, EE_DD], ids=["uniform", "ee-dd"])
@pytest.mark.parametrize("agents", [1, 3])
def test_no_chatter(phik: FloatArray, agents: int) -> None:
    model = SingleIntegrator()
    starts = [(0.2, 0.3, 0.0), (0.8, 0.7, 0.0), (0.4, 0.9, 0.0)][:agents]
    run = simulate(ergodic(model), model, phik, starts, 600)
    assert reversal_fraction(run.controls) < 0.05


def test_uses_the_speed_it_has() -> None:
    model = SingleIntegrator(speed=0.8)
    run = simulate(ergodic(model), model, UNIFORM, [(0.2, 0.3, 0.0), (0.6, 0.6, 0.0)], 600)
    speeds = np.linalg.norm(run.controls, axis=2)
    assert speeds.max() <= 0.8 + 1e-12
    assert speeds.mean() >= 0.9 * 0.8


def test_unicycle_moves_at_full_speed_in_the_open() -> None:
    model = Unicycle()
    run = simulate(ergodic(model), model, UNIFORM, [(0.5, 0.5, 0.0)], 300)
    assert np.mean(run.controls[:, 0, 0]) >= 0.9 * model.speed


def _turn_beside_a_peer(peer_prediction: float | None) -> float:
    """The turn rate a rover heading east at (0.5, 0.5) chooses when a peer drives east
    2.5 m north of it (on a 50 m field) into a strip nobody has covered (y 0.55-0.65)."""
    model = Unicycle(speed=0.04, turn_rate=0.8)
    options = {} if peer_prediction is None else {"peer_prediction": peer_prediction}
    controller = ErgodicController(BASIS, model, DT, **options)
    axis = (np.arange(40) + 0.5) / 40
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    covered = grid[(grid[:, 1] < 0.55) | (grid[:, 1] > 0.65)]
    seconds = 30.0
    own = BASIS.values(covered).mean(axis=0) * seconds
    peer_integral = own.copy()
    own_weight = peer_weight = seconds
    state, peer = np.array([0.5, 0.5, 0.0]), np.array([[0.5, 0.55]])
    for _ in range(3):  # the others' rate is news from one tick to the next
        swarm = (own + peer_integral) / (own_weight + peer_weight)
        output = controller.step(
            state, own / own_weight, own_weight, swarm, own_weight + peer_weight, 2, UNIFORM
        )
        own = own + DT * BASIS.values(state[None, :2])[0]
        peer_integral = peer_integral + DT * BASIS.values(peer)[0]
        own_weight, peer_weight = own_weight + DT, peer_weight + DT
    return float(output.control[1])


def test_unicycle_leaves_a_deficit_to_the_peer_already_in_it() -> None:
    # Predicted over the plan alone (gain 1.6, or 0), the others leave the strip unfilled
    # and the rover turns north into it, beside its peer: the pairing of the replica's seed
    # 1. Predicted over a turn (10, the default again since the planner's #16 fix), the peer
    # fills it and the rover turns away.
    assert _turn_beside_a_peer(0.0) > 0.0
    assert _turn_beside_a_peer(1.6) > 0.0
    assert _turn_beside_a_peer(None) < 0.0
    assert _turn_beside_a_peer(10.0) < 0.0


def _share_within(positions: FloatArray, centre: tuple[float, float], radius: float) -> float:
    d = np.hypot(positions[..., 0] - centre[0], positions[..., 1] - centre[1])
    return float(np.mean(d <= radius))


@pytest.mark.parametrize("law", ["ergodic", "smc"])
def test_avoids_the_dd_and_visits_the_ee(law: str) -> None:
    model = SingleIntegrator()
    make = ergodic(model) if law == "ergodic" else smc(model)
    starts = [(0.1, 0.1, 0.0), (0.5, 0.5, 0.0), (0.9, 0.8, 0.0)]
    run = simulate(make, model, EE_DD, starts, 600)
    visited = run.positions[100:]  # after the first 10 s
    uniform_share = math.pi * SIGMA**2
    assert _share_within(visited, DD_CENTRE, SIGMA) < 0.35 * uniform_share
    assert _share_within(visited, EE_CENTRE, SIGMA) > 3.0 * uniform_share


class WrappedSingle(SingleIntegrator):
    """Not one of the fast-path types: exercises the generic control-affine kernel."""


class WrappedDouble(DoubleIntegrator):
    pass


@pytest.mark.parametrize("model", [WrappedSingle(), WrappedDouble()], ids=["single", "double"])
def test_generic_kernel_covers(model: Dynamics) -> None:
    run = simulate(ergodic(model), model, UNIFORM, [(0.5, 0.4, 0.0)], 300)
    assert run.metrics[-1] < 0.1 * run.metrics[9]
    out = run.outputs[-1]
    horizon = ErgodicController(BASIS, model, DT).horizon
    assert out.plan.shape == (horizon, model.state_dim)
    assert out.plan_controls.shape == (horizon, model.control_dim)


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_output_shapes(model: Dynamics) -> None:
    ck = BASIS.values(np.array([[0.5, 0.5]]))[0]
    state = model.state_from((0.5, 0.5), (0.0, 0.0), 0.0)
    out = ErgodicController(BASIS, model, DT, horizon=15).step(state, ck, 2.0, ck, 6.0, 3, UNIFORM)
    assert out.control.shape == (model.control_dim,)
    assert out.plan.shape == (15, model.state_dim)
    assert out.plan_controls.shape == (15, model.control_dim)
    assert np.array_equal(out.plan_controls[0], out.control)
    out = SMCController(BASIS, model, DT).step(state, ck, 2.0, ck, 6.0, 3, UNIFORM)
    assert out.control.shape == (model.control_dim,)
    assert out.plan.shape == (1, model.state_dim)


def test_smc_direction_descends_the_potential() -> None:
    model = SingleIntegrator()
    state = np.array([0.3, 0.6])
    ck = BASIS.values(np.array([[0.8, 0.2]]))[0]  # everything so far spent at (0.8, 0.2)
    out = SMCController(BASIS, model, DT).step(state, ck, 5.0, ck, 5.0, 1, UNIFORM)
    deviation = 5.0 * (ck - UNIFORM)
    grad = BASIS.weighted_gradient(BASIS.weights * deviation, state[None, :])[0]
    assert np.allclose(out.control, -grad / np.linalg.norm(grad))


def test_first_tick_with_no_history_moves() -> None:
    model = SingleIntegrator()
    state = np.array([0.3, 0.3])
    ck = BASIS.values(state[None, :])[0]
    for controller in (ErgodicController(BASIS, model, DT), SMCController(BASIS, model, DT)):
        out = controller.step(state, ck, 0.0, ck, 0.0, 1, UNIFORM)
        assert math.isclose(float(np.linalg.norm(out.control)), 1.0)


# -- bad arguments --------------------------------------------------------------------------


def _good_inputs() -> dict[str, object]:
    ck = BASIS.values(np.array([[0.5, 0.5]]))[0]
    return {
        "state": np.array([0.5, 0.5]),
        "own_ck": ck,
        "own_weight": 1.0,
        "swarm_ck": ck,
        "swarm_weight": 2.0,
        "agents": 2,
        "phik": UNIFORM,
    }


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("state", np.array([np.nan, 0.5]), "state must be finite"),
        ("state", np.array([0.5, np.inf]), "state must be finite"),
        ("state", np.array([0.5, 0.5, 0.5]), r"state must have shape \(2,\), got \(3,\)"),
        ("own_ck", np.zeros((9, 9)), r"own_ck must have shape \(10, 10\), got \(9, 9\)"),
        ("swarm_ck", np.zeros(100), r"swarm_ck must have shape \(10, 10\), got \(100,\)"),
        ("phik", np.full((10, 10), np.nan), "phik must be finite"),
        ("own_weight", -1.0, "own_weight must be a finite number >= 0"),
        ("swarm_weight", math.nan, "swarm_weight must be a finite number >= 0"),
        ("agents", 0, "agents must be an integer >= 1"),
        ("agents", 2.5, "agents must be an integer >= 1"),
    ],
)
@pytest.mark.parametrize("law", ["ergodic", "smc"])
def test_bad_step_arguments(name: str, value: object, message: str, law: str) -> None:
    model = SingleIntegrator()
    controller = (
        ErgodicController(BASIS, model, DT) if law == "ergodic" else SMCController(BASIS, model, DT)
    )
    inputs = _good_inputs()
    inputs[name] = value
    with pytest.raises(ValueError, match=message):
        controller.step(**inputs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"horizon": 0}, "horizon must be an integer >= 1"),
        ({"horizon": 2.5}, "horizon must be an integer >= 1"),
        ({"R": -1.0}, "R must be a positive finite number"),
        ({"R": [[1.0, 2.0], [2.0, 1.0]]}, "R must be positive definite"),
        ({"R": [1.0, 2.0, 3.0]}, "R must be a number, 2 numbers"),
        ({"barrier_weight": -1.0}, "barrier_weight must be a finite number >= 0"),
        ({"blend": 0.0}, r"blend must lie in \(0, 1\]"),
        ({"max_turn": 0.0}, "max_turn must be a positive finite number"),
        ({"peer_prediction": math.inf}, "peer_prediction must be a finite number >= 0"),
    ],
)
def test_bad_construction(options: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ErgodicController(BASIS, SingleIntegrator(), DT, **options)  # type: ignore[arg-type]


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf])
def test_bad_dt(dt: float) -> None:
    with pytest.raises(ValueError, match="dt must be a positive finite number"):
        ErgodicController(BASIS, SingleIntegrator(), dt)
    with pytest.raises(ValueError, match="dt must be a positive finite number"):
        SMCController(BASIS, SingleIntegrator(), dt)


def test_integral_float_horizon_from_a_config_table() -> None:
    assert ErgodicController(BASIS, SingleIntegrator(), DT, horizon=15.0).horizon == 15


def test_horizon_one_is_smc() -> None:
    # With the forcing sampled where each step starts, rho(t0) is SMC's B: same direction
    # (with the current sample at the trapezoid's weight, as SMC's statistics hold it).
    model = SingleIntegrator()
    rng = np.random.default_rng(3)
    ours = ErgodicController(BASIS, model, DT, horizon=1, max_turn=180.0, current_weight=0.5)
    base = SMCController(BASIS, model, DT)
    for _ in range(20):
        state = rng.uniform(0.2, 0.8, size=2)
        ck = BASIS.values(rng.uniform(0, 1, size=(1, 2)))[0]
        a = ours.step(state, ck, 3.0, ck, 9.0, 3, EE_DD).control
        b = base.step(state, ck, 3.0, ck, 9.0, 3, EE_DD).control
        assert np.allclose(a, b, atol=1e-9)
