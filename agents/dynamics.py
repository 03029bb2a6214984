"""Control-affine dynamics models: x' = g(x) + h(x) u.

Every model gives the controller what the paper's adjoint needs: the drift g, its Jacobian
dg/dx (equal to df/dx, since h(x) u is handled by the model's `jacobian`), the control matrix
h(x), and the projection of the state onto the exploration space (x, y). All functions take a
batch of states, shape (H, n), so a whole horizon is one call. Units are workspace units and
seconds. Models are frozen value objects built from plain numbers (a config table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _check_states(states: object, n: int) -> FloatArray:
    array = np.asarray(states, dtype=np.float64)
    given = array.shape
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n:
        raise ValueError(f"states must have shape (H, {n}), got {given}")
    return array


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


class Dynamics(Protocol):
    """What the controller and the simulators need of a vehicle model."""

    name: ClassVar[str]
    state_dim: ClassVar[int]
    control_dim: ClassVar[int]

    @property
    def max_speed(self) -> float: ...

    def drift(self, states: FloatArray) -> FloatArray:
        """g(x): (H, n) -> (H, n)."""
        ...

    def control_matrix(self, states: FloatArray) -> FloatArray:
        """h(x): (H, n) -> (H, n, m)."""
        ...

    def jacobian(self, states: FloatArray, controls: FloatArray) -> FloatArray:
        """df/dx of f(x, u) = g(x) + h(x) u: (H, n), (H, m) -> (H, n, n)."""
        ...

    def saturate(self, controls: FloatArray) -> FloatArray:
        """Project controls onto the admissible set: (H, m) -> (H, m)."""
        ...

    def full_speed(self, controls: FloatArray, states: FloatArray) -> FloatArray:
        """Rescale controls so the vehicle moves at its top speed along the same direction."""
        ...

    def step(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        """Advance one state (n,) by one step under a held control (m,)."""
        ...

    def position(self, states: FloatArray) -> FloatArray:
        """The exploration coordinates: (H, n) -> (H, 2)."""
        ...

    def velocity(self, state: FloatArray, control: FloatArray) -> tuple[float, float]:
        """The planar velocity (units/s) that state and control produce."""
        ...

    def state_from(
        self, position: tuple[float, float], velocity: tuple[float, float], heading: float
    ) -> FloatArray:
        """This model's state (n,) from what a vehicle reports."""
        ...


def _limit_norm(vectors: FloatArray, limit: float) -> FloatArray:
    norms = np.linalg.norm(vectors, axis=-1, keepdims=True)
    factor = np.minimum(1.0, limit / np.maximum(norms, 1e-300))
    return vectors * factor


def _to_norm(vectors: FloatArray, limit: float) -> FloatArray:
    norms = np.linalg.norm(vectors, axis=-1, keepdims=True)
    safe = np.where(norms > 1e-12, norms, 1.0)
    return np.where(norms > 1e-12, vectors * (limit / safe), vectors)


@dataclass(frozen=True)
class SingleIntegrator:
    """x = (px, py), u = (vx, vy), |u| <= speed."""

    speed: float = 1.0
    name: ClassVar[str] = "single_integrator"
    state_dim: ClassVar[int] = 2
    control_dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _positive("speed", self.speed)

    @property
    def max_speed(self) -> float:
        return self.speed

    def drift(self, states: FloatArray) -> FloatArray:
        return np.zeros_like(_check_states(states, 2))

    def control_matrix(self, states: FloatArray) -> FloatArray:
        s = _check_states(states, 2)
        return np.broadcast_to(np.eye(2), (s.shape[0], 2, 2)).copy()

    def jacobian(self, states: FloatArray, controls: FloatArray) -> FloatArray:
        return np.zeros((_check_states(states, 2).shape[0], 2, 2))

    def saturate(self, controls: FloatArray) -> FloatArray:
        return _limit_norm(np.asarray(controls, dtype=np.float64), self.speed)

    def full_speed(self, controls: FloatArray, states: FloatArray) -> FloatArray:
        return _to_norm(np.asarray(controls, dtype=np.float64), self.speed)

    def step(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        return np.asarray(state, dtype=np.float64) + dt * np.asarray(control, dtype=np.float64)

    def position(self, states: FloatArray) -> FloatArray:
        return _check_states(states, 2)

    def velocity(self, state: FloatArray, control: FloatArray) -> tuple[float, float]:
        return (float(control[0]), float(control[1]))

    def state_from(
        self, position: tuple[float, float], velocity: tuple[float, float], heading: float
    ) -> FloatArray:
        return np.array(position, dtype=np.float64)


@dataclass(frozen=True)
class DoubleIntegrator:
    """x = (px, py, vx, vy), u = (ax, ay), |u| <= accel, |v| <= speed (velocity clipped)."""

    speed: float = 1.0
    accel: float = 2.0
    name: ClassVar[str] = "double_integrator"
    state_dim: ClassVar[int] = 4
    control_dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _positive("speed", self.speed)
        _positive("accel", self.accel)

    @property
    def max_speed(self) -> float:
        return self.speed

    def drift(self, states: FloatArray) -> FloatArray:
        s = _check_states(states, 4)
        out = np.zeros_like(s)
        out[:, 0:2] = s[:, 2:4]
        return out

    def control_matrix(self, states: FloatArray) -> FloatArray:
        s = _check_states(states, 4)
        h = np.zeros((s.shape[0], 4, 2))
        h[:, 2, 0] = 1.0
        h[:, 3, 1] = 1.0
        return h

    def jacobian(self, states: FloatArray, controls: FloatArray) -> FloatArray:
        s = _check_states(states, 4)
        a = np.zeros((s.shape[0], 4, 4))
        a[:, 0, 2] = 1.0
        a[:, 1, 3] = 1.0
        return a

    def saturate(self, controls: FloatArray) -> FloatArray:
        return _limit_norm(np.asarray(controls, dtype=np.float64), self.accel)

    def full_speed(self, controls: FloatArray, states: FloatArray) -> FloatArray:
        return _to_norm(np.asarray(controls, dtype=np.float64), self.accel)

    def step(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        s = np.asarray(state, dtype=np.float64)
        a = np.asarray(control, dtype=np.float64)
        v_new = _limit_norm(s[2:4] + dt * a, self.speed)
        p_new = s[0:2] + 0.5 * dt * (s[2:4] + v_new)
        return np.concatenate([p_new, v_new])

    def position(self, states: FloatArray) -> FloatArray:
        return _check_states(states, 4)[:, 0:2]

    def velocity(self, state: FloatArray, control: FloatArray) -> tuple[float, float]:
        return (float(state[2]), float(state[3]))

    def state_from(
        self, position: tuple[float, float], velocity: tuple[float, float], heading: float
    ) -> FloatArray:
        return np.array([position[0], position[1], velocity[0], velocity[1]], dtype=np.float64)


@dataclass(frozen=True)
class Unicycle:
    """Skid-steer / unicycle rover: x = (px, py, theta), u = (v, omega).

    v in [min_speed, speed] (min_speed < 0 allows reversing), |omega| <= turn_rate.
    """

    speed: float = 1.0
    turn_rate: float = 3.0
    min_speed: float = 0.0
    name: ClassVar[str] = "unicycle"
    state_dim: ClassVar[int] = 3
    control_dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _positive("speed", self.speed)
        _positive("turn_rate", self.turn_rate)
        if not (math.isfinite(self.min_speed) and -self.speed <= self.min_speed <= self.speed):
            raise ValueError(f"min_speed must lie in [-speed, speed], got {self.min_speed!r}")

    @property
    def max_speed(self) -> float:
        return self.speed

    def drift(self, states: FloatArray) -> FloatArray:
        return np.zeros_like(_check_states(states, 3))

    def control_matrix(self, states: FloatArray) -> FloatArray:
        s = _check_states(states, 3)
        h = np.zeros((s.shape[0], 3, 2))
        h[:, 0, 0] = np.cos(s[:, 2])
        h[:, 1, 0] = np.sin(s[:, 2])
        h[:, 2, 1] = 1.0
        return h

    def jacobian(self, states: FloatArray, controls: FloatArray) -> FloatArray:
        s = _check_states(states, 3)
        u = np.asarray(controls, dtype=np.float64).reshape(-1, 2)
        a = np.zeros((s.shape[0], 3, 3))
        a[:, 0, 2] = -u[:, 0] * np.sin(s[:, 2])
        a[:, 1, 2] = u[:, 0] * np.cos(s[:, 2])
        return a

    def saturate(self, controls: FloatArray) -> FloatArray:
        u = np.array(controls, dtype=np.float64)
        u[..., 0] = np.clip(u[..., 0], self.min_speed, self.speed)
        u[..., 1] = np.clip(u[..., 1], -self.turn_rate, self.turn_rate)
        return u

    def full_speed(self, controls: FloatArray, states: FloatArray) -> FloatArray:
        u = self.saturate(controls)
        u[..., 0] = self.speed
        return u

    def step(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        px, py, theta = (float(v) for v in state)
        v, omega = float(control[0]), float(control[1])
        # Exact integration of the unicycle under held (v, omega): arcs, not Euler chords.
        # The arc's chord is v dt sinc(omega dt / 2) along the mid heading; this form has no
        # cancellation for small omega dt (v / omega * (sin(b) - sin(a)) loses digits).
        half = 0.5 * omega * dt
        chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
        px += chord * math.cos(theta + half)
        py += chord * math.sin(theta + half)
        theta += omega * dt
        theta = math.atan2(math.sin(theta), math.cos(theta))
        return np.array([px, py, theta])

    def position(self, states: FloatArray) -> FloatArray:
        return _check_states(states, 3)[:, 0:2]

    def velocity(self, state: FloatArray, control: FloatArray) -> tuple[float, float]:
        heading = float(state[2])
        return (float(control[0]) * math.cos(heading), float(control[0]) * math.sin(heading))

    def state_from(
        self, position: tuple[float, float], velocity: tuple[float, float], heading: float
    ) -> FloatArray:
        return np.array([position[0], position[1], heading], dtype=np.float64)


MODELS: dict[str, type[SingleIntegrator] | type[DoubleIntegrator] | type[Unicycle]] = {
    SingleIntegrator.name: SingleIntegrator,
    DoubleIntegrator.name: DoubleIntegrator,
    Unicycle.name: Unicycle,
}


def make_dynamics(name: str, **limits: float) -> Dynamics:
    """Build a model from its name and limits (a config table); unknown names raise ValueError."""
    try:
        model = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown dynamics {name!r}; choose one of {sorted(MODELS)}") from None
    try:
        return model(**limits)
    except TypeError as err:
        raise ValueError(f"bad limits for {name}: {err}") from None
