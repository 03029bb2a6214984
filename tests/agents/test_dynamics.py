"""agents.dynamics: step vs. the control-affine form, Jacobians, limits, construction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.dynamics import (
    MODELS,
    DoubleIntegrator,
    Dynamics,
    SingleIntegrator,
    Unicycle,
    make_dynamics,
)

MODEL_LIST: list[Dynamics] = [
    SingleIntegrator(speed=0.5),
    DoubleIntegrator(speed=0.5, accel=1.5),
    Unicycle(speed=0.4, turn_rate=2.0, min_speed=-0.2),
]
IDS = [m.name for m in MODEL_LIST]
small = st.floats(-1.0, 1.0, allow_nan=False)


def f(model: Dynamics, state: np.ndarray, control: np.ndarray) -> np.ndarray:
    """x' = g(x) + h(x) u for one state (n,) and control (m,)."""
    return model.drift(state)[0] + model.control_matrix(state)[0] @ control


def random_state(model: Dynamics, values: np.ndarray) -> np.ndarray:
    state = values[: model.state_dim].copy()
    if isinstance(model, DoubleIntegrator):
        state[2:4] *= 0.3  # below the speed limit so the clip is inactive
    return state


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
@settings(max_examples=25, deadline=None)
@given(values=arrays(np.float64, 4, elements=small), control=arrays(np.float64, 2, elements=small))
def test_step_matches_the_control_affine_form(
    model: Dynamics, values: np.ndarray, control: np.ndarray
) -> None:
    state = random_state(model, values)
    u = model.saturate(control[None, :] * 0.5)[0]
    dt = 1e-6
    moved = model.step(state, u, dt)
    difference = moved - state
    if isinstance(model, Unicycle):
        difference[2] = math.remainder(difference[2], 2 * math.pi)
    np.testing.assert_allclose(difference / dt, f(model, state, u), atol=1e-5)


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
@settings(max_examples=25, deadline=None)
@given(values=arrays(np.float64, 4, elements=small), control=arrays(np.float64, 2, elements=small))
def test_jacobian_is_the_derivative_of_f(
    model: Dynamics, values: np.ndarray, control: np.ndarray
) -> None:
    state = values[: model.state_dim]
    eps = 1e-6
    numeric = np.empty((model.state_dim, model.state_dim))
    for j in range(model.state_dim):
        step = np.zeros(model.state_dim)
        step[j] = eps
        numeric[:, j] = (f(model, state + step, control) - f(model, state - step, control)) / (
            2 * eps
        )
    analytic = model.jacobian(state[None, :], control[None, :])[0]
    np.testing.assert_allclose(analytic, numeric, atol=1e-7)


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
def test_batched_shapes(model: Dynamics) -> None:
    states = np.zeros((7, model.state_dim))
    controls = np.zeros((7, model.control_dim))
    assert model.drift(states).shape == (7, model.state_dim)
    assert model.control_matrix(states).shape == (7, model.state_dim, model.control_dim)
    assert model.jacobian(states, controls).shape == (7, model.state_dim, model.state_dim)
    assert model.position(states).shape == (7, 2)
    assert model.saturate(controls).shape == (7, model.control_dim)


def within_limits(model: Dynamics, u: np.ndarray) -> bool:
    tol = 1e-12
    if isinstance(model, SingleIntegrator):
        return bool(np.all(np.linalg.norm(u, axis=-1) <= model.speed + tol))
    if isinstance(model, DoubleIntegrator):
        return bool(np.all(np.linalg.norm(u, axis=-1) <= model.accel + tol))
    assert isinstance(model, Unicycle)
    return bool(
        np.all(u[:, 0] >= model.min_speed - tol)
        and np.all(u[:, 0] <= model.speed + tol)
        and np.all(np.abs(u[:, 1]) <= model.turn_rate + tol)
    )


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
@settings(max_examples=25, deadline=None)
@given(controls=arrays(np.float64, (6, 2), elements=st.floats(-50, 50)))
def test_saturate_stays_within_limits_and_is_idempotent(
    model: Dynamics, controls: np.ndarray
) -> None:
    u = model.saturate(controls)
    assert within_limits(model, u)
    np.testing.assert_allclose(model.saturate(u), u, atol=1e-12)
    inside = model.saturate(controls * 1e-3)  # admissible controls are left alone
    if within_limits(model, controls * 1e-3):
        np.testing.assert_allclose(inside, controls * 1e-3, atol=1e-15)


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
@settings(max_examples=25, deadline=None)
@given(controls=arrays(np.float64, (5, 2), elements=st.floats(0.01, 5.0)))
def test_full_speed_hits_the_top_speed(model: Dynamics, controls: np.ndarray) -> None:
    states = np.zeros((5, model.state_dim))
    u = model.full_speed(controls, states)
    if isinstance(model, SingleIntegrator):
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), model.speed)
        np.testing.assert_allclose(
            u / np.linalg.norm(u, axis=1, keepdims=True),
            controls / np.linalg.norm(controls, axis=1, keepdims=True),
        )
    elif isinstance(model, DoubleIntegrator):
        np.testing.assert_allclose(np.linalg.norm(u, axis=1), model.accel)
    else:
        assert isinstance(model, Unicycle)
        np.testing.assert_allclose(u[:, 0], model.speed)
        assert np.all(np.abs(u[:, 1]) <= model.turn_rate)
    for state, control in zip(states, u, strict=True):
        moved = model.step(state, control, 1e-3)
        velocity = model.velocity(moved, control)
        assert math.hypot(*velocity) <= model.max_speed * (1 + 1e-9)


def test_double_integrator_clips_velocity() -> None:
    model = DoubleIntegrator(speed=0.5, accel=2.0)
    state = np.array([0.0, 0.0, 0.5, 0.0])
    moved = model.step(state, np.array([2.0, 0.0]), 0.5)
    assert np.linalg.norm(moved[2:4]) == pytest.approx(0.5)


def test_unicycle_step_is_the_exact_arc() -> None:
    model = Unicycle(speed=1.0, turn_rate=3.0)
    state = np.array([0.2, 0.3, 0.4])
    control = np.array([0.8, 1.7])
    exact = model.step(state, control, 0.7)
    fine = state.copy()
    for _ in range(7000):
        fine = fine + 1e-4 * f(model, fine, control)
    np.testing.assert_allclose(exact[:2], fine[:2], atol=1e-4)
    assert math.remainder(exact[2] - fine[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("omega", [0.0, 1e-12, 6e-8, 1e-3])
def test_unicycle_small_turns_lose_no_digits(omega: float) -> None:
    # regression: v / omega * (sin(theta + omega dt) - sin(theta)) cancelled for omega dt ~ 1e-13
    model = Unicycle(speed=1.0, turn_rate=3.0)
    state = np.array([1.0, 1.0, 1.0])
    dt = 1e-6
    moved = model.step(state, np.array([0.5, omega]), dt)
    heading = 1.0 + 0.5 * omega * dt
    np.testing.assert_allclose(
        (moved[:2] - state[:2]) / dt, [0.5 * math.cos(heading), 0.5 * math.sin(heading)], rtol=1e-9
    )


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
def test_state_from_round_trips_position_and_velocity(model: Dynamics) -> None:
    heading = 0.6
    velocity = (0.3 * math.cos(heading), 0.3 * math.sin(heading))
    state = model.state_from((0.25, 0.75), velocity, heading)
    assert state.shape == (model.state_dim,)
    np.testing.assert_allclose(model.position(state)[0], [0.25, 0.75])
    control = np.array([0.3, 0.0]) if isinstance(model, Unicycle) else np.array(velocity)
    np.testing.assert_allclose(model.velocity(state, control), velocity, atol=1e-12)


def test_make_dynamics_builds_every_model_and_rejects_bad_tables() -> None:
    for name, model in MODELS.items():
        built = make_dynamics(name, speed=0.7)
        assert isinstance(built, model) and built.max_speed == 0.7
    with pytest.raises(ValueError, match="unknown dynamics 'boat'"):
        make_dynamics("boat")
    with pytest.raises(ValueError, match="bad limits for unicycle"):
        make_dynamics("unicycle", wings=2.0)
    with pytest.raises(ValueError, match="speed must be a positive finite number"):
        make_dynamics("single_integrator", speed=-1.0)
    with pytest.raises(ValueError, match="accel must be a positive finite number"):
        DoubleIntegrator(accel=math.nan)
    with pytest.raises(ValueError, match=r"min_speed must lie in \[-speed, speed\]"):
        Unicycle(speed=1.0, min_speed=-2.0)


@pytest.mark.parametrize("model", MODEL_LIST, ids=IDS)
def test_states_of_the_wrong_shape_raise(model: Dynamics) -> None:
    n = model.state_dim
    with pytest.raises(ValueError, match=rf"states must have shape \(H, {n}\), got \(4, {n + 1}\)"):
        model.drift(np.zeros((4, n + 1)))
