"""Per-model rollout and adjoint of the ergodic law, on plain floats where that is faster.

Each kernel keeps the warm-started plan of one model and turns one tick's forcing into the
control to apply; `agents.ergodic.ErgodicController` picks the kernel for its model.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from agents.basis import FloatArray
from agents.checks import Inputs
from agents.control import ControlOutput
from agents.dynamics import DoubleIntegrator, Dynamics, SingleIntegrator, Unicycle
from agents.forcing import Forcing, Terms
from agents.walls import (
    barrier_gradient,
    bounce,
    brake_double_integrator,
    fallback_direction,
    fold,
    safe_unicycle,
)

__all__ = [
    "DoubleIntegratorKernel",
    "GenericKernel",
    "Kernel",
    "KernelOwner",
    "SingleIntegratorKernel",
    "UnicycleKernel",
]


class KernelOwner(Protocol):
    """What a kernel reads of the controller that owns it (`agents.ergodic.ErgodicController`)."""

    dynamics: Dynamics
    dt: float
    horizon: int
    lengths: tuple[float, float]
    barrier_weight: float
    barrier_band: float
    blend: float
    max_turn: float
    R_inv: FloatArray
    n: int
    m: int
    forcing: Forcing


class Kernel(Protocol):
    def reset(self) -> None: ...

    def step(self, inputs: Inputs, weights: Terms, shares: Terms) -> ControlOutput: ...


class SingleIntegratorKernel:
    """x = (px, py), u = velocity. The plan lives in the unfolded (mirrored) plane.

    The plan is a flat list of floats (ux, uy per step) and the rollout, adjoint and
    folding run on plain floats: with a horizon of a few steps, numpy's per-call overhead
    is what costs, not the arithmetic. Only the forcing (K^2 work per point) uses numpy.
    """

    def __init__(self, owner: KernelOwner, model: SingleIntegrator) -> None:
        self.o = owner
        h = owner.horizon
        self.speed = model.speed
        self.u: list[float] = [0.0] * (2 * h)
        self.points = np.empty((h, 2))
        self._points_flat = self.points.reshape(-1)
        # u = -R^-1 rho, rho = dt * (reverse cumsum of the forcing): one (2, 2) product.
        gain = -owner.dt * owner.R_inv.T
        self.gain = (float(gain[0, 0]), float(gain[0, 1]), float(gain[1, 0]), float(gain[1, 1]))
        self.length = np.array(owner.lengths)
        self.fresh = True
        self.last: tuple[float, float] | None = None

    def reset(self) -> None:
        self.u = [0.0] * (2 * self.o.horizon)
        self.fresh = True
        self.last = None

    def _rollout(self, x: float, y: float) -> list[float]:
        """x0, y0, x1, y1, ...: the start and the H planned points (unfolded), flat."""
        dt = self.o.dt
        out = [x, y]
        u = self.u
        for i in range(0, len(u), 2):
            x += dt * u[i]
            y += dt * u[i + 1]
            out.append(x)
            out.append(y)
        return out

    def step(self, inputs: Inputs, weights: Terms, shares: Terms) -> ControlOutput:
        o = self.o
        h = o.horizon
        state = inputs.state
        u = self.u
        if not self.fresh:
            u[:-2] = u[2:]
        x, y = float(state[0]), float(state[1])
        rolled = self._rollout(x, y)
        self._points_flat[:] = rolled[: 2 * h]
        g_array = o.forcing(self.points, weights, shares)
        if o.barrier_weight > 0.0:
            g_array = g_array + self._barrier(self.points)
        g = g_array.reshape(-1).tolist()
        g00, g01, g10, g11 = self.gain
        blend = o.blend if not self.fresh else 1.0
        speed = self.speed
        # Adjoint of x' = u (df/dx = 0): a reverse cumulative sum of the forcing; each step's
        # direction at full speed (a step with no information keeps its old control).
        rx = ry = 0.0
        for i in range(h - 1, -1, -1):
            rx += g[2 * i]
            ry += g[2 * i + 1]
            tx = rx * g00 + ry * g10
            ty = rx * g01 + ry * g11
            if blend < 1.0:
                tx = blend * tx + (1.0 - blend) * u[2 * i]
                ty = blend * ty + (1.0 - blend) * u[2 * i + 1]
            norm = math.hypot(tx, ty)
            if norm > 1e-12:
                scale = speed / norm
                u[2 * i] = tx * scale
                u[2 * i + 1] = ty * scale
        ux, uy = u[0], u[1]
        if ux == 0.0 and uy == 0.0:
            fx, fy = fallback_direction(x, y, o.lengths)
            u[:] = [speed * fx, speed * fy] * h
            ux, uy = u[0], u[1]
        if self.last is not None and o.max_turn < math.pi:
            lx, ly = self.last
            cross = lx * uy - ly * ux
            dot = lx * ux + ly * uy
            angle = math.atan2(cross, dot)
            if abs(angle) > o.max_turn:
                turn = math.copysign(o.max_turn, angle)
                c, s = math.cos(turn), math.sin(turn)
                ux, uy = c * lx - s * ly, s * lx + c * ly
        ux, uy, flip_x, flip_y = bounce(x, y, ux, uy, o.dt, o.lengths)
        self.last = (ux, uy)
        # Mirror the rest of the plan with the agent, so it continues the reflected path.
        if flip_x:
            u[0::2] = [-v for v in u[0::2]]
        if flip_y:
            u[1::2] = [-v for v in u[1::2]]
        u[0] = ux
        u[1] = uy
        self.fresh = False
        # The predicted states, folded back into the workspace: |((p + L) mod 2L) - L|.
        l1, l2 = o.lengths
        p1, p2 = 2.0 * l1, 2.0 * l2
        plan = self._rollout(x, y)[2:]
        for i in range(0, 2 * h, 2):
            plan[i] = abs((plan[i] + l1) % p1 - l1)
            plan[i + 1] = abs((plan[i + 1] + l2) % p2 - l2)
        return ControlOutput(
            np.array((ux, uy)), np.array(plan).reshape(h, 2), np.array(u).reshape(h, 2)
        )

    def _barrier(self, pts: FloatArray) -> FloatArray:
        o = self.o
        folded, sign = fold(pts, self.length)
        out = np.zeros_like(pts)
        for i in range(pts.shape[0]):
            for axis in range(2):
                out[i, axis] = sign[i, axis] * barrier_gradient(
                    float(folded[i, axis]), o.lengths[axis], o.barrier_band, o.barrier_weight
                )
        return out


class DoubleIntegratorKernel:
    """x = (px, py, vx, vy), u = acceleration; rollout and adjoint on plain floats.

    The plan and the rollout are flat lists of floats (2 and 4 per step): turning those into
    arrays is what costs here, not the arithmetic.
    """

    def __init__(self, owner: KernelOwner, model: DoubleIntegrator) -> None:
        self.o = owner
        self.model = model
        self.u: list[float] = []
        self.fresh = True
        r = owner.R_inv
        self.r = (float(r[0, 0]), float(r[0, 1]), float(r[1, 0]), float(r[1, 1]))
        self.reset()

    def reset(self) -> None:
        self.u = [0.0] * (2 * self.o.horizon)
        self.fresh = True

    def _rollout(self, state: FloatArray) -> list[float]:
        # As DoubleIntegrator.step: velocity clipped to the top speed, trapezoid position.
        dt = self.o.dt
        half = 0.5 * dt
        vmax = self.model.speed
        vmax_sq = vmax * vmax
        px, py, vx, vy = float(state[0]), float(state[1]), float(state[2]), float(state[3])
        out = [px, py, vx, vy]
        u = self.u
        for i in range(0, len(u), 2):
            nvx = vx + dt * u[i]
            nvy = vy + dt * u[i + 1]
            speed_sq = nvx * nvx + nvy * nvy
            if speed_sq > vmax_sq:
                shrink = vmax / math.sqrt(speed_sq)
                nvx *= shrink
                nvy *= shrink
            px += half * (vx + nvx)
            py += half * (vy + nvy)
            vx, vy = nvx, nvy
            out += (px, py, vx, vy)
        return out

    def step(self, inputs: Inputs, weights: Terms, shares: Terms) -> ControlOutput:
        o = self.o
        dt, h = o.dt, o.horizon
        accel = self.model.accel
        u = self.u
        if not self.fresh:
            u += u[-2:]
            del u[:2]
        states = self._rollout(inputs.state)
        points = np.array(states[: 4 * h]).reshape(h, 4)[:, :2]
        g = o.forcing(points, weights, shares).tolist()
        w, band = o.barrier_weight, o.barrier_band
        high_x, high_y = o.lengths[0] - band, o.lengths[1] - band
        blend = o.blend if not self.fresh else 1.0
        r00, r01, r10, r11 = self.r
        # Backward: rho_p' = -forcing, rho_v' = -rho_p (dp/dt = v); u = -R^-1 rho_v.
        rpx = rpy = rvx = rvy = 0.0
        for i in range(h - 1, -1, -1):
            fx, fy = g[i]
            x, y = states[4 * i], states[4 * i + 1]
            if w > 0.0 and not (band <= x <= high_x and band <= y <= high_y):
                fx += barrier_gradient(x, o.lengths[0], band, w)
                fy += barrier_gradient(y, o.lengths[1], band, w)
            rvx += dt * rpx
            rvy += dt * rpy
            rpx += dt * fx
            rpy += dt * fy
            tx = -(r00 * rvx + r01 * rvy)
            ty = -(r10 * rvx + r11 * rvy)
            if blend < 1.0:
                tx = (1.0 - blend) * u[2 * i] + blend * tx
                ty = (1.0 - blend) * u[2 * i + 1] + blend * ty
            norm = math.hypot(tx, ty)
            if norm > 1e-12:
                u[2 * i] = accel * tx / norm
                u[2 * i + 1] = accel * ty / norm
        if u[0] == 0.0 and u[1] == 0.0:
            fx0, fy0 = fallback_direction(states[0], states[1], o.lengths)
            u[:] = [accel * fx0, accel * fy0] * h
        safe = brake_double_integrator(self.model, inputs.state, u[0], u[1], dt, o.lengths)
        u[0], u[1] = safe
        self.fresh = False
        plan = np.array(self._rollout(inputs.state)[4:]).reshape(h, 4)
        return ControlOutput(np.array(safe), plan, np.array(u).reshape(h, 2))


class UnicycleKernel:
    """x = (px, py, theta), u = (v, omega); rollout (exact arcs) and adjoint on plain floats.

    The plan is a flat list (v, omega per step), the rollout one of (x, y, theta, cos, sin).
    """

    def __init__(self, owner: KernelOwner, model: Unicycle) -> None:
        self.o = owner
        self.model = model
        self.u: list[float] = []
        self.fresh = True
        # h(x)^T rho = (cos rho_x + sin rho_y, rho_theta); the v row is overruled by full speed.
        r = owner.R_inv
        self.r10, self.r11 = float(r[1, 0]), float(r[1, 1])
        self.reset()

    def reset(self) -> None:
        self.u = [self.model.speed, 0.0] * self.o.horizon
        self.fresh = True

    def _rollout(self, state: FloatArray) -> list[float]:
        """(x, y, theta, cos theta, sin theta) per step, exact arcs as `Unicycle.step`.

        theta is left unwrapped and each step's sine and cosine are the next step's, so a
        step costs two trigonometric calls.
        """
        dt = self.o.dt
        x, y, theta = float(state[0]), float(state[1]), float(state[2])
        c, s = math.cos(theta), math.sin(theta)
        out = [x, y, theta, c, s]
        u = self.u
        for i in range(0, len(u), 2):
            v, omega = u[i], u[i + 1]
            if abs(omega) < 1e-9:
                x += v * dt * c
                y += v * dt * s
            else:
                theta += omega * dt
                c_next, s_next = math.cos(theta), math.sin(theta)
                radius = v / omega
                x += radius * (s_next - s)
                y += radius * (c - c_next)
                c, s = c_next, s_next
            out += (x, y, theta, c, s)
        return out

    def step(self, inputs: Inputs, weights: Terms, shares: Terms) -> ControlOutput:
        o = self.o
        dt, h = o.dt, o.horizon
        model = self.model
        u = self.u
        if not self.fresh:
            u += u[-2:]
            del u[:2]
        states = self._rollout(inputs.state)
        points = np.array(states[: 5 * h]).reshape(h, 5)[:, :2]
        g = o.forcing(points, weights, shares).tolist()
        w, band = o.barrier_weight, o.barrier_band
        high_x, high_y = o.lengths[0] - band, o.lengths[1] - band
        rate, speed = model.turn_rate, model.speed
        r10, r11 = self.r10, self.r11
        blend = o.blend if not self.fresh else 1.0
        rx = ry = rt = 0.0
        for i in range(h - 1, -1, -1):
            j = 5 * i
            x, y, c, s = states[j], states[j + 1], states[j + 3], states[j + 4]
            # df/dtheta = v (-sin, cos): the heading feels the positional adjoint ahead of it.
            rt += dt * u[2 * i] * (-s * rx + c * ry)
            fx, fy = g[i]
            if w > 0.0 and not (band <= x <= high_x and band <= y <= high_y):
                fx += barrier_gradient(x, o.lengths[0], band, w)
                fy += barrier_gradient(y, o.lengths[1], band, w)
            rx += dt * fx
            ry += dt * fy
            omega = -(r10 * (c * rx + s * ry) + r11 * rt)
            if blend < 1.0:
                omega = (1.0 - blend) * u[2 * i + 1] + blend * omega
            u[2 * i] = speed
            u[2 * i + 1] = rate if omega > rate else (-rate if omega < -rate else omega)
        v0, w0 = safe_unicycle(model, inputs.state, u[0], u[1], dt, o.lengths)
        u[0], u[1] = v0, w0
        self.fresh = False
        rolled = np.array(self._rollout(inputs.state)[5:]).reshape(h, 5)
        plan = rolled[:, :3].copy()
        # As `Unicycle.step` reports it: the heading wrapped to (-pi, pi].
        plan[:, 2] = np.arctan2(rolled[:, 4], rolled[:, 3])
        return ControlOutput(np.array((v0, w0)), plan, np.array(u).reshape(h, 2))


class GenericKernel:
    """Any control-affine model through the `Dynamics` batch methods (slower, but general).

    The exploration coordinates must be the first two state components (as in every model
    here); walls are kept by the barrier alone.
    """

    def __init__(self, owner: KernelOwner) -> None:
        self.o = owner
        model = owner.dynamics
        probe = np.arange(1.0, model.state_dim + 1.0)[None, :]
        if not np.array_equal(np.asarray(model.position(probe)), probe[:, :2]):
            raise ValueError(f"{model.name}: the first two state components must be the position")
        self.u = np.zeros((owner.horizon, owner.m))
        self.fresh = True

    def reset(self) -> None:
        self.u = np.zeros((self.o.horizon, self.o.m))
        self.fresh = True

    def _keep_inside(self, state: FloatArray, control: FloatArray) -> FloatArray:
        """One step of lookahead: the first of the control, its sign-mirrored variants, and
        shorter versions of those, whose next position lies inside (else the least outside).

        For a velocity-like control this is the mirror at the wall; a model with momentum
        needs more than one step of warning, which only the barrier in the plan gives.
        """
        model, dt, (l1, l2) = self.o.dynamics, self.o.dt, self.o.lengths
        best, best_out = control, math.inf
        signs = [
            np.array([1.0 if (mask >> j) & 1 == 0 else -1.0 for j in range(self.o.m)])
            for mask in range(2**self.o.m)
        ]
        for scale in (1.0, 0.5, 0.25, 0.0):
            for sign in signs:
                candidate = control * sign * scale
                p = model.step(state, candidate, dt)
                out = max(0.0, -p[0]) + max(0.0, p[0] - l1) + max(0.0, -p[1]) + max(0.0, p[1] - l2)
                if out == 0.0:
                    return np.asarray(candidate, dtype=np.float64)
                if out < best_out:
                    best, best_out = candidate, out
        return np.asarray(best, dtype=np.float64)

    def _rollout(self, state: FloatArray) -> FloatArray:
        model, dt = self.o.dynamics, self.o.dt
        states = np.empty((self.o.horizon + 1, self.o.n))
        states[0] = state
        for i in range(self.o.horizon):
            states[i + 1] = model.step(states[i], self.u[i], dt)
        return states

    def step(self, inputs: Inputs, weights: Terms, shares: Terms) -> ControlOutput:
        o = self.o
        model, dt, h = o.dynamics, o.dt, o.horizon
        if not self.fresh:
            self.u = np.concatenate([self.u[1:], self.u[-1:]])
        states = self._rollout(inputs.state)
        forcing = np.zeros((h, o.n))
        forcing[:, :2] = o.forcing(states[:h, :2], weights, shares)
        if o.barrier_weight > 0.0:
            for i in range(h):
                for axis in range(2):
                    forcing[i, axis] += barrier_gradient(
                        float(states[i, axis]), o.lengths[axis], o.barrier_band, o.barrier_weight
                    )
        jac = model.jacobian(states[:h], self.u)
        hmat = model.control_matrix(states[:h])
        rho = np.zeros(o.n)
        target = np.empty((h, o.m))
        for i in range(h - 1, -1, -1):
            rho = rho + dt * (forcing[i] + jac[i].T @ rho)
            target[i] = -o.R_inv @ (hmat[i].T @ rho)
        if o.blend < 1.0 and not self.fresh:
            target = (1.0 - o.blend) * self.u + o.blend * target
        live = np.linalg.norm(target, axis=1) > 1e-12
        new = model.full_speed(model.saturate(target), states[:h])
        self.u = np.where(live[:, None], new, self.u)
        self.fresh = False
        control = self._keep_inside(
            inputs.state, np.asarray(model.full_speed(self.u[:1], states[:1])[0], dtype=np.float64)
        )
        self.u[0] = control
        plan = self._rollout(inputs.state)[1:]
        return ControlOutput(control.copy(), plan, self.u.copy())
