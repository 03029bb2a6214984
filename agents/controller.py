"""Control laws for one agent behind one interface: the paper's ergodic controller and SMC.

Both laws see the same inputs each tick: the agent's state, its own time average, the swarm's
time-weighted combination of all time averages it hears, how many agents that counts, and the
target's coefficients phi_k. Both return the control to hold for the next `dt` seconds, and a
short predicted path. Neither keeps a clock, draws random numbers or does I/O, so the same
inputs always give bit-identical outputs (replay and the in-process simulator rely on it).

`ErgodicController` is the decentralized ergodic controller of Prabhakar et al. (after
Abraham & Murphey 2018) in receding-horizon form. The agent's cost is the swarm's metric
integrated over the horizon,

    J = int_0^T Phi(t + s) ds,   Phi = 1/2 sum_k Lambda_k S_k^2,   S_k = W (c_k - phi_k),

where W is the seconds the swarm's statistics represent, so S_k is the swarm's cumulative
deviation from the target, history included (the horizon alone is useless: the metric is about
the whole trajectory). Phi is the paper's metric times W^2 / 2, i.e. a time-varying q that
keeps the cost's scale stationary while E falls by orders of magnitude. Along the horizon S_k
is predicted for the whole swarm: this agent's planned contribution plus the others', who are
assumed to keep adding at the rate they added over the last tick (estimated from the shared
statistics alone, see `_PeerNews`). The adjoint is the paper's equation with the
horizon-integrated deviation M_k(t) = int_t^T S_k in place of the constant (c_k - phi_k):

    rho' = -sum_k Lambda_k M_k(t) dF_k/dx - df/dx^T rho,   rho(T) = 0,
    u*   = -R^-1 h(x)^T rho,

integrated backward over the plan with the forcing sampled at the start of each step, so that
rho(t) includes the forcing at the agent's current position (with the horizon 1 this is
exactly SMC's direction). The control is then applied at the vehicle's full speed.

`SMCController` is Spectral Multiscale Coverage (Mathew & Mezic 2011), the classic baseline.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.dynamics import DoubleIntegrator, Dynamics, SingleIntegrator, Unicycle

__all__ = [
    "ControlOutput",
    "Controller",
    "ErgodicController",
    "SMCController",
]


@dataclass(frozen=True)
class ControlOutput:
    """What a controller returns each tick.

    control (m,): hold this for the next dt. plan (H, n): the predicted states after each of
    the next H steps. plan_controls (H, m): the controls of that prediction (row 0 = control).
    """

    control: FloatArray
    plan: FloatArray
    plan_controls: FloatArray


class Controller(Protocol):
    def reset(self) -> None:
        """Forget any plan (e.g. after a restart or a long telemetry gap)."""
        ...

    def step(
        self,
        state: FloatArray,
        own_ck: FloatArray,
        own_weight: float,
        swarm_ck: FloatArray,
        swarm_weight: float,
        agents: int,
        phik: FloatArray,
    ) -> ControlOutput:
        """One tick. state (n,); own_ck, swarm_ck, phik (K, K); weights in seconds; agents >= 1."""
        ...


# -- input checks ---------------------------------------------------------------------------


def _check_positive(name: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return number


def _check_nonnegative(name: str, value: object) -> float:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (math.isfinite(number) and number >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return number


def _check_count(name: str, value: object, minimum: int) -> int:
    # Config tables hand numbers over as floats; an integral float is an honest integer.
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    integral = isinstance(value, int | np.integer) or (
        isinstance(value, float | np.floating) and math.isfinite(value) and value == int(value)
    )
    if not integral:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    number = int(value)  # type: ignore[call-overload]
    if number < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return number


def _finite_array(name: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    # One reduction instead of an isfinite pass: NaN and inf both survive a sum.
    if not math.isfinite(float(array.sum())) and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    return array


class _Inputs(NamedTuple):
    """One tick's checked inputs (a tuple: cheaper to build every tick than a dataclass)."""

    state: FloatArray
    own: FloatArray
    own_weight: float
    swarm: FloatArray
    weight: float
    agents: int
    phik: FloatArray


def _check_inputs(
    basis: CosineBasis,
    n: int,
    state: object,
    own_ck: object,
    own_weight: object,
    swarm_ck: object,
    swarm_weight: object,
    agents: object,
    phik: object,
) -> _Inputs:
    shape = basis.shape
    x = _finite_array("state", state, (n,))
    own = _finite_array("own_ck", own_ck, shape)
    own_w = _check_nonnegative("own_weight", own_weight)
    swarm = _finite_array("swarm_ck", swarm_ck, shape)
    weight = _check_nonnegative("swarm_weight", swarm_weight)
    count = _check_count("agents", agents, 1)
    target = _finite_array("phik", phik, shape)
    return _Inputs(x, own, own_w, swarm, weight, count, target)


# -- walls ----------------------------------------------------------------------------------


def _fold(values: FloatArray, length: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """Reflect unbounded coordinates into [0, length]: (folded, d folded / d value = +-1).

    The cosine basis is even and 2L-periodic, so F_k at an unfolded point equals F_k at its
    folded image: a plan may run straight through a wall and its cost is that of the
    reflected path. `length` broadcasts against `values` (one per column for (H, 2) points).
    """
    period = 2.0 * np.asarray(length)
    wrapped = np.mod(values, period)
    upper = wrapped > length
    return np.where(upper, period - wrapped, wrapped), np.where(upper, -1.0, 1.0)


def _barrier_gradient(coordinate: float, length: float, band: float, weight: float) -> float:
    """d/dx of weight * (band - distance to the nearest wall)^2 inside the band, 0 outside."""
    if coordinate < band:
        return -2.0 * weight * (band - coordinate)
    if coordinate > length - band:
        return 2.0 * weight * (coordinate - (length - band))
    return 0.0


def _bounce(
    x: float, y: float, ux: float, uy: float, dt: float, lengths: tuple[float, float]
) -> tuple[float, float, bool, bool]:
    """A held velocity whose step would leave the workspace is mirrored at that wall.

    Returns (ux, uy, flipped_x, flipped_y). Mirroring keeps full speed; clipping would park
    the agent on the wall, where every dF_k/dx normal to it vanishes.
    """
    flip_x = not (0.0 <= x + dt * ux <= lengths[0])
    flip_y = not (0.0 <= y + dt * uy <= lengths[1])
    if flip_x:
        ux = -ux
    if flip_y:
        uy = -uy
    # A step longer than the workspace itself: shorten it rather than leave.
    scale = 1.0
    for p, u, length in ((x, ux, lengths[0]), (y, uy, lengths[1])):
        end = p + dt * u
        if end > length and u > 0:
            scale = min(scale, (length - p) / (dt * u))
        elif end < 0.0 and u < 0:
            scale = min(scale, -p / (dt * u))
    scale = max(scale, 0.0)
    return ux * scale, uy * scale, flip_x, flip_y


def _brake_double_integrator(
    model: DoubleIntegrator,
    state: FloatArray,
    ax: float,
    ay: float,
    dt: float,
    lengths: tuple[float, float],
) -> tuple[float, float]:
    """Keep a double integrator able to stop before every wall.

    Per axis, the state after this step must still stop inside under braking at accel/sqrt(2)
    (both axes may have to brake at once); where it would not, that axis brakes now. The
    trapezoid integration of `DoubleIntegrator.step` stops from v in v^2 / (2 b) (plus at most
    b dt^2 in the last, partial step).
    """
    brake = model.accel / math.sqrt(2.0)
    px, py, vx, vy = (float(v) for v in state)
    out = [ax, ay]
    override = False
    for axis, (p, v, a, length) in enumerate(((px, vx, ax, lengths[0]), (py, vy, ay, lengths[1]))):
        v_next = v + dt * a
        p_next = p + 0.5 * dt * (v + v_next)
        stop = v_next * v_next / (2.0 * brake) + brake * dt * dt
        if (v_next > 0 and p_next + stop > length) or (v_next < 0 and p_next - stop < 0.0):
            out[axis] = -brake if v_next > 0 else brake
            override = True
    if override:
        # The braking axis takes its share of the acceleration limit; the other the rest.
        for axis in range(2):
            out[axis] = min(max(out[axis], -brake), brake)
    return out[0], out[1]


def _unicycle_circle_fits(
    x: float, y: float, theta: float, radius: float, lengths: tuple[float, float]
) -> bool:
    """Whether a full max-rate turning circle, to either side, lies inside the workspace.

    Such a circle is an escape that is always available: turning at the maximum rate keeps
    the vehicle on it forever. Requiring one at the next state makes staying inside an
    invariant.
    """
    if radius <= 0.0:
        return 0.0 <= x <= lengths[0] and 0.0 <= y <= lengths[1]
    nx, ny = -math.sin(theta) * radius, math.cos(theta) * radius
    for sign in (1.0, -1.0):
        cx, cy = x + sign * nx, y + sign * ny
        if radius <= cx <= lengths[0] - radius and radius <= cy <= lengths[1] - radius:
            return True
    return False


def _unicycle_arc(
    x: float, y: float, theta: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """Exact integration under held (v, omega), as `Unicycle.step`, on floats."""
    if abs(omega) < 1e-9:
        return x + v * dt * math.cos(theta), y + v * dt * math.sin(theta), theta
    new_theta = theta + omega * dt
    x += v / omega * (math.sin(new_theta) - math.sin(theta))
    y += v / omega * (math.cos(theta) - math.cos(new_theta))
    return x, y, math.atan2(math.sin(new_theta), math.cos(new_theta))


def _safe_unicycle(
    model: Unicycle,
    state: FloatArray,
    v: float,
    omega: float,
    dt: float,
    lengths: tuple[float, float],
) -> tuple[float, float]:
    """The fastest (v, omega) near the wanted one after which an escape circle still fits.

    Candidates in order: the wanted turn at speed v, the hardest turn to the wanted side, the
    hardest turn to the other; then the same at v/2, v/4, ... v/32 (a tighter circle fits
    closer to a wall); then turning on the spot (always safe while min_speed <= 0; otherwise
    the slowest allowed speed, turning hard).
    """
    x, y, theta = (float(s) for s in state)
    rate = model.turn_rate
    side = 1.0 if omega >= 0 else -1.0
    floor = max(model.min_speed, 0.0)
    speed = v
    for _ in range(6):
        if speed < floor:
            break
        for turn in (omega, side * rate, -side * rate):
            nx, ny, nt = _unicycle_arc(x, y, theta, speed, turn, dt)
            if _unicycle_circle_fits(nx, ny, nt, speed / rate, lengths):
                return speed, turn
        speed *= 0.5
    return floor, side * rate


# -- the ergodic forcing --------------------------------------------------------------------

# Weights of the swarm's c_k, phi_k and the others' recent rate in S_k.
_Terms = tuple[float, float, float]


class _Forcing:
    """sum_k Lambda_k M_k(t_i) dF_k/dx at the H points where the plan starts each step.

    M_k(t_i) = sum_{j >= i} S_k(t_j) (times dt): the sensitivity of the horizon-integrated cost
    to the agent's statistics at t_i. S_k(t_j) is the swarm's deviation now, plus this agent's
    predicted contribution (trapezoid increments, as `TimeAverage` adds them), plus the
    others' predicted contribution, minus the target's share of all those seconds.

    Everything in S_k(t_j) is linear in a few (K, K) arrays: this agent's F_k(x_l) along the
    plan, the swarm's c_k, phi_k and the others' recent rate. So all M_k(t_i) come from one
    matrix product mix (H, H + 3) @ rows (H + 3, K^2), where only the last three columns of
    mix change from tick to tick (they carry the weights and the agent count). Everything
    works in h_k-scaled units (F_k h_k is a plain product of cosines); all buffers are
    allocated once.
    """

    # Rows after the H rows of F(x_l): the swarm's c_k, phi_k, the others' recent rate.
    SWARM, TARGET, RATE = range(3)

    def __init__(self, basis: CosineBasis, dt: float, horizon: int) -> None:
        h, k = horizon, basis.k
        self.dt = dt
        self.horizon = horizon
        self.k = k
        self.wave = np.stack([basis.wave[0], basis.wave[1]])  # (2, K)
        self.norms = np.ascontiguousarray(basis.norms.reshape(k * k))
        self.contract = np.ascontiguousarray((basis.weights / basis.norms**2).reshape(k * k))
        # trapezoid[j, l]: the weight of F(x_l) in this agent's integral over [t_0, t_j].
        trapezoid = np.zeros((h, h))
        for j in range(1, h):
            trapezoid[j, 0] += 0.5
            trapezoid[j, 1:j] += 1.0
            trapezoid[j, j] += 0.5
        tail = np.triu(np.ones((h, h)))  # tail[i, j] = 1 for j >= i: the sum over t_j >= t_i
        steps = np.arange(h, dtype=np.float64)
        self.count = h - steps  # how many t_j >= t_i
        self.elapsed = dt * (tail @ steps)  # sum over t_j >= t_i of (t_j - t_0)
        self.mix = np.zeros((h, h + 3))
        self.mix[:, :h] = dt * (tail @ trapezoid)
        self.time_terms = np.stack([self.count, self.elapsed], axis=1)  # (H, 2)
        self.coefficients = np.empty((2, 3))
        self.rows = np.zeros((h + 3, k * k))  # finite from the start: a zero weight times NaN
        self.angles = np.empty((h, 2, k))
        self.cos = np.empty((h, 2, k))
        self.sin = np.empty((h, 2, k))
        self.m = np.empty((h, k * k))
        self.partial = np.empty((h, 2, k))
        self.gradient = np.empty((h, 2))

    def load(self, inputs: _Inputs) -> None:
        """Take this tick's swarm statistics and target."""
        h = self.horizon
        np.multiply(inputs.swarm.reshape(-1), self.norms, out=self.rows[h + self.SWARM])
        np.multiply(inputs.phik.reshape(-1), self.norms, out=self.rows[h + self.TARGET])

    @property
    def rate_row(self) -> FloatArray:
        """Where `_PeerNews` writes the others' rate, h_k-scaled, (K^2,)."""
        return self.rows[self.horizon + self.RATE]

    def __call__(self, points: FloatArray, weights: _Terms, shares: _Terms) -> FloatArray:
        """Forcing (H, 2) at points (H, 2).

        The extra rows enter M_k(t_i) as count_i * weights + elapsed_i * shares, where count_i
        and elapsed_i are the number of t_j >= t_i and the sum of their (t_j - t_0): the
        deviation now is counted at every t_j, the per-second terms in proportion to time.
        The result is normalized to a largest component of 1 (or is all zero), see
        `ErgodicController`.
        """
        h, k = self.horizon, self.k
        coefficients = self.coefficients
        coefficients[0] = weights
        coefficients[1] = shares
        np.matmul(self.time_terms, coefficients, out=self.mix[:, h:])
        np.multiply(points[:, :, None], self.wave, out=self.angles)
        np.cos(self.angles, out=self.cos)
        np.sin(self.angles, out=self.sin)
        self.sin *= self.wave
        cx = self.cos[:, 0, :]
        cy = self.cos[:, 1, :]
        np.multiply(cx[:, :, None], cy[:, None, :], out=self.rows[:h].reshape(h, k, k))
        m = self.m
        np.matmul(self.mix, self.rows, out=m)
        m *= self.contract
        m3 = m.reshape(h, k, k)
        partial = self.partial
        # sum_ab dcos_x[a] M[a, b] cos_y[b] and sum_ab cos_x[a] M[a, b] dcos_y[b], per point.
        np.matmul(m3, cy[:, :, None], out=partial[:, 0, :, None])
        np.matmul(cx[:, None, :], m3, out=partial[:, 1, None, :])
        partial *= self.sin
        g = self.gradient
        np.sum(partial, axis=2, out=g)
        # d cos(a x)/dx = -a sin(a x); normalization makes dt a pure convention here.
        scale = max(float(g.max()), -float(g.min()))
        if scale > 0.0 and math.isfinite(scale):
            g *= -1.0 / scale
        else:
            g.fill(0.0)
        return g


# -- model kernels --------------------------------------------------------------------------

_DEFAULTS: dict[str, dict[str, float]] = {
    # horizon: steps; barrier: weight in units of the normalized ergodic forcing.
    SingleIntegrator.name: {
        "horizon": 3,
        "barrier_weight": 0.0,
        "R": 1.0,
        "peer_prediction": 1.6,
        "max_turn": 120.0,
    },
    DoubleIntegrator.name: {"horizon": 8, "barrier_weight": 30.0, "R": 1.0, "peer_prediction": 1.6},
    Unicycle.name: {"horizon": 8, "barrier_weight": 30.0, "R": 0.003, "peer_prediction": 1.6},
}
_GENERIC_DEFAULTS = {"horizon": 8, "barrier_weight": 30.0, "R": 1.0, "peer_prediction": 1.6}


# Ticks an estimate of the others' rate is kept while no news of them arrives (1 s at 10 Hz).
_NEWS_TICKS = 10


class _PeerNews:
    """The others' recent rate of F_k per agent-second, from the shared statistics alone.

    Their combined integral is I_o = W c_swarm - w c_own over W_o = W - w. Between two ticks
    it becomes I_o' = d I_o + (what they added), with d the statistics' decay per tick (1
    without memory), taken from this agent's own weight (w' = d w + dt; all agents share the
    memory setting). So (I_o' - d I_o) / (W_o' - d W_o) is the others' rate over their latest
    news: where they are now, not where they have been on average. With exact sharing each
    tick it is exact; with peers publishing less often it is the publishing peers' rate over
    their last period, kept through ticks without news for up to `_NEWS_TICKS`. A change in
    the number of agents restarts it. One call per tick of dt is assumed.
    """

    def __init__(self, basis: CosineBasis, dt: float) -> None:
        size = basis.k * basis.k
        self.dt = dt
        self.norms = np.ascontiguousarray(basis.norms.reshape(size))
        self.current = np.zeros(size)  # I_o now
        self.before = np.zeros(size)  # I_o a tick ago
        self.tmp = np.empty(size)
        self.previous: tuple[float, float, int] | None = None  # W_o, w, N a tick ago
        self.valid = False
        self.age = 0

    def reset(self) -> None:
        self.previous = None
        self.valid = False

    def update(self, inputs: _Inputs, rate: FloatArray) -> bool:
        """Refresh `rate` (h_k-scaled, (K^2,)) if there is news; whether it holds an estimate."""
        if inputs.agents < 2:
            self.reset()
            return False
        others = inputs.weight - inputs.own_weight
        current, before = self.current, self.before
        np.multiply(inputs.swarm.reshape(-1), inputs.weight, out=current)
        np.multiply(inputs.own.reshape(-1), inputs.own_weight, out=self.tmp)
        current -= self.tmp
        previous = self.previous
        self.previous = (others, inputs.own_weight, inputs.agents)
        # The next tick's "before" is this tick's I_o: swap the buffers instead of copying.
        self.current, self.before = before, current
        if previous is None or previous[2] != inputs.agents:
            self.valid = False
            return False
        decay = 1.0
        if previous[1] > 0.0:
            decay = min(max((inputs.own_weight - self.dt) / previous[1], 0.0), 1.0)
        news = others - decay * previous[0]
        if news > 0.5 * self.dt:
            np.multiply(before, decay, out=self.tmp)
            np.subtract(current, self.tmp, out=rate)
            rate *= self.norms
            rate *= 1.0 / news
            self.valid = True
            self.age = 0
            return True
        self.age += 1
        if self.age > _NEWS_TICKS:
            self.valid = False
        return self.valid


class ErgodicController:
    """The paper's decentralized ergodic controller, receding horizon, warm-started.

    Each tick: shift the previous plan one step; roll the model forward over `horizon` steps
    from the current state; compute the ergodic forcing along the rollout from the predicted
    swarm deviation S_k (module docstring); integrate the adjoint rho backward (with
    -df/dx^T rho and the wall barrier); set the plan to u = -R^-1 h(x)^T rho, saturated and
    at full speed; apply its first control, after the model's wall safety.

    What was measured (single integrators |u| <= 1, dt = 0.1, K = 10, exact sharing), as the
    geometric mean over seeds of per-seed ratios E_ours / E_SMC. Variants were told apart on
    dev seeds 5-24 by the far less noisy time average of log(W^2 E) over 30-60 s (N = 6):

    - Others assumed to add at the target's rate (no peer prediction): horizon 1 is SMC;
      H = 2 / 3 lose (1.25 / 1.5 on uniform); a terminal cost, or the forcing only at the
      predicted points (the literal law, which chatters), lose more. Others at their
      long-run average rate: no better. This is the tie, or loss, that the notes report:
      each agent plans against a deviation that five others are about to change.
    - Others at their rate over the last tick (`_PeerNews`), gain 1: 0.51 / 0.15 / 0.37
      (uniform / bimodal / ee-dd) at H = 3; gain 1.6: 0.36 / 0.06-0.09 / 0.28-0.30 (gains
      1.3-2 alike, 0.7 worse); H = 3-4 best, H = 8 back to 1.1 on uniform. With peers
      publishing at 2 Hz instead of every tick, and with a 20-60 s memory, it holds (N = 6:
      0.35-0.6, N = 3: 0.6-0.8).
    - Damping the plan update (`blend` < 1) loses (x2 at blend 0.5); capping the turn of the
      applied direction at 120 degrees per tick (`max_turn`, single integrator only) costs
      nothing measurable and removes the > 150-degree reversals that otherwise come with
      0.1-wide bumps crossed at 0.1 per tick (35 % of the ticks on bimodal, for SMC too).

    The defaults, on `tools.bench coverage` at 60 s (seeds 5-34; seeds 0-4 in the report):
    N = 6: 0.40 [95% CI 0.34, 0.48] / 0.094 [0.07, 0.12] / 0.30 [0.23, 0.39]; N = 3: 0.56 /
    0.26 / 0.55; N = 1 (no peers, the lookahead alone): 0.93 / 0.83 / 1.06, a tie.

    Scaling: the forcing is normalized each tick to a largest component of 1 (q chosen per
    tick), so R and the barrier weight mean the same thing at t = 1 s and at t = 1 h. For the
    single integrator only the direction matters and walls are handled by reflecting the
    plan (the cosine basis is mirror-symmetric at the walls), which beat a barrier; the other
    models use the quadratic barrier in the plan plus a safety filter on the applied control
    (braking for the double integrator, slowing when no turning circle fits for the
    unicycle) so that they stay inside; any other control-affine model gets the barrier and
    a one-step lookahead that keeps the next position inside where its controls allow.

    Parameters (defaults per model in `_DEFAULTS`)
    ----------
    horizon: steps of dt in the plan, >= 1.
    R: control weight: a positive number (R I), m positive numbers (diagonal) or an (m, m)
        symmetric positive definite matrix. For the single integrator only its shape matters.
    barrier_weight, barrier_band: the wall barrier, weight * (band - d)^2 at a distance d <
        band from a wall, in units of the normalized forcing.
    blend: fraction of the new -R^-1 h^T rho taken into the plan each tick (1 = the law).
    max_turn: degrees the applied direction of a single integrator may turn per tick.
    peer_prediction: the gain on the others' predicted contribution (0 = they add at the
        target's rate, i.e. leave S_k alone).
    """

    def __init__(
        self,
        basis: CosineBasis,
        dynamics: Dynamics,
        dt: float,
        horizon: int | float | None = None,
        R: float | Sequence[float] | FloatArray | None = None,
        barrier_weight: float | None = None,
        barrier_band: float = 0.02,
        blend: float = 1.0,
        max_turn: float | None = None,
        peer_prediction: float | None = None,
    ) -> None:
        self.basis = basis
        self.dynamics = dynamics
        self.dt = _check_positive("dt", dt)
        defaults = _DEFAULTS.get(dynamics.name, _GENERIC_DEFAULTS)
        self.horizon = _check_count(
            "horizon", defaults["horizon"] if horizon is None else horizon, 1
        )
        weight = defaults["barrier_weight"] if barrier_weight is None else barrier_weight
        self.barrier_weight = _check_nonnegative("barrier_weight", weight)
        self.barrier_band = _check_nonnegative("barrier_band", barrier_band)
        self.blend = float(blend)
        if not (math.isfinite(self.blend) and 0.0 < self.blend <= 1.0):
            raise ValueError(f"blend must lie in (0, 1], got {blend!r}")
        gain = defaults["peer_prediction"] if peer_prediction is None else peer_prediction
        self.peer_prediction = _check_nonnegative("peer_prediction", gain)
        turn = defaults.get("max_turn", 180.0) if max_turn is None else max_turn
        self.max_turn = math.radians(_check_positive("max_turn", turn))
        self._news = _PeerNews(basis, self.dt)
        self.n = dynamics.state_dim
        self.m = dynamics.control_dim
        self.R_inv = _inverse_weight(defaults["R"] if R is None else R, self.m)
        self.lengths = basis.lengths
        self._forcing = _Forcing(basis, self.dt, self.horizon)
        if type(dynamics) is SingleIntegrator:
            self._kernel: _Kernel = _SingleIntegratorKernel(self, dynamics)
        elif type(dynamics) is DoubleIntegrator:
            self._kernel = _DoubleIntegratorKernel(self, dynamics)
        elif type(dynamics) is Unicycle:
            self._kernel = _UnicycleKernel(self, dynamics)
        else:
            self._kernel = _GenericKernel(self)

    def reset(self) -> None:
        self._kernel.reset()
        self._news.reset()

    def step(
        self,
        state: FloatArray,
        own_ck: FloatArray,
        own_weight: float,
        swarm_ck: FloatArray,
        swarm_weight: float,
        agents: int,
        phik: FloatArray,
    ) -> ControlOutput:
        """One tick; see `Controller.step`. Called once per dt (the peers' rate assumes it)."""
        inputs = _check_inputs(
            self.basis, self.n, state, own_ck, own_weight, swarm_ck, swarm_weight, agents, phik
        )
        forcing = self._forcing
        forcing.load(inputs)
        weight = inputs.weight
        n_others = inputs.agents - 1
        # S_k now = W (swarm - phi); each second of this agent's is owed phi_k, ...
        weights = (weight, -weight, 0.0)
        shares = (0.0, -1.0, 0.0)
        if self._news.update(inputs, forcing.rate_row) and self.peer_prediction > 0.0:
            # ... and each other agent is predicted to go on adding at its recent rate.
            c = self.peer_prediction * n_others
            shares = (0.0, -(1.0 + c), c)
        return self._kernel.step(inputs, weights, shares)


def _inverse_weight(R: object, m: int) -> FloatArray:
    array = np.asarray(R, dtype=np.float64)
    if array.ndim == 0:
        array = np.eye(m) * _check_positive("R", float(array))
    elif array.shape == (m,):
        if not np.all(np.isfinite(array)) or np.any(array <= 0):
            raise ValueError(f"R must have positive finite entries, got {array.tolist()}")
        array = np.diag(array)
    elif array.shape == (m, m):
        if not np.all(np.isfinite(array)) or not np.allclose(array, array.T):
            raise ValueError("R must be a finite symmetric matrix")
        if np.any(np.linalg.eigvalsh(array) <= 0):
            raise ValueError("R must be positive definite")
    else:
        raise ValueError(
            f"R must be a number, {m} numbers or an ({m}, {m}) matrix, got shape {array.shape}"
        )
    return np.asarray(np.linalg.inv(array))


class _Kernel(Protocol):
    def reset(self) -> None: ...

    def step(self, inputs: _Inputs, weights: _Terms, shares: _Terms) -> ControlOutput: ...


def _fallback_direction(x: float, y: float, lengths: tuple[float, float]) -> tuple[float, float]:
    """Where to go with no ergodic information at all (no time, no deviation): the centre."""
    dx, dy = 0.5 * lengths[0] - x, 0.5 * lengths[1] - y
    norm = math.hypot(dx, dy)
    return (dx / norm, dy / norm) if norm > 1e-9 else (1.0, 0.0)


class _SingleIntegratorKernel:
    """x = (px, py), u = velocity. The plan lives in the unfolded (mirrored) plane."""

    def __init__(self, owner: ErgodicController, model: SingleIntegrator) -> None:
        self.o = owner
        h = owner.horizon
        self.speed = model.speed
        self.u = np.zeros((h, 2))
        self.points = np.empty((h + 1, 2))
        self.rho = np.empty((h, 2))
        self.target = np.empty((h, 2))
        self.norms = np.empty(h)
        # u = -R^-1 rho, rho = dt * (reverse cumsum of the forcing): one (2, 2) product.
        self.gain = np.ascontiguousarray(-owner.dt * owner.R_inv.T)
        self.length = np.array(owner.lengths)
        self.period = 2.0 * self.length
        self.fresh = True
        self.last: tuple[float, float] | None = None

    def reset(self) -> None:
        self.u.fill(0.0)
        self.fresh = True
        self.last = None

    def _rollout(self, state: FloatArray) -> FloatArray:
        pts = self.points
        pts[0] = state
        ahead = pts[1:]
        np.cumsum(self.u, axis=0, out=ahead)
        ahead *= self.o.dt
        ahead += state
        return pts

    def step(self, inputs: _Inputs, weights: _Terms, shares: _Terms) -> ControlOutput:
        o = self.o
        h = o.horizon
        state = inputs.state
        u = self.u
        if not self.fresh:
            u[:-1] = u[1:]
        pts = self._rollout(state)
        g = o._forcing(pts[:h], weights, shares)
        if o.barrier_weight > 0.0:
            g = g + self._barrier(pts[:h])
        rho = self.rho
        # Adjoint of x' = u (df/dx = 0): a reverse cumulative sum of the forcing.
        np.cumsum(g[::-1], axis=0, out=rho[::-1])
        target = self.target
        np.matmul(rho, self.gain, out=target)
        if o.blend < 1.0 and not self.fresh:
            target *= o.blend
            target += (1.0 - o.blend) * u
        norms = self.norms
        np.hypot(target[:, 0], target[:, 1], out=norms)
        if float(norms.min()) > 1e-12:
            # Full speed along each planned direction (agents that creep cover badly).
            np.divide(self.speed, norms, out=norms)
            np.multiply(target, norms[:, None], out=u)
        else:
            # Steps with no information keep the old plan (all of it at t = 0: no deviation).
            for i in range(h):
                if norms[i] > 1e-12:
                    u[i] = target[i] * (self.speed / norms[i])
        x, y = float(state[0]), float(state[1])
        ux, uy = float(u[0, 0]), float(u[0, 1])
        if ux == 0.0 and uy == 0.0:
            fx, fy = _fallback_direction(x, y, o.lengths)
            u[:] = (self.speed * fx, self.speed * fy)
            ux, uy = float(u[0, 0]), float(u[0, 1])
        if self.last is not None and o.max_turn < math.pi:
            lx, ly = self.last
            cross = lx * uy - ly * ux
            dot = lx * ux + ly * uy
            angle = math.atan2(cross, dot)
            if abs(angle) > o.max_turn:
                turn = math.copysign(o.max_turn, angle)
                c, s = math.cos(turn), math.sin(turn)
                ux, uy = c * lx - s * ly, s * lx + c * ly
        ux, uy, flip_x, flip_y = _bounce(x, y, ux, uy, o.dt, o.lengths)
        self.last = (ux, uy)
        # Mirror the rest of the plan with the agent, so it continues the reflected path.
        if flip_x:
            u[:, 0] *= -1.0
        if flip_y:
            u[:, 1] *= -1.0
        u[0, 0] = ux
        u[0, 1] = uy
        self.fresh = False
        # The predicted states, folded back into the workspace: |((p + L) mod 2L) - L|.
        plan = self._rollout(state)[1:] + self.length
        np.mod(plan, self.period, out=plan)
        plan -= self.length
        np.abs(plan, out=plan)
        return ControlOutput(np.array((ux, uy)), plan, u.copy())

    def _barrier(self, pts: FloatArray) -> FloatArray:
        o = self.o
        folded, sign = _fold(pts, self.length)
        out = np.zeros_like(pts)
        for i in range(pts.shape[0]):
            for axis in range(2):
                out[i, axis] = sign[i, axis] * _barrier_gradient(
                    float(folded[i, axis]), o.lengths[axis], o.barrier_band, o.barrier_weight
                )
        return out


class _DoubleIntegratorKernel:
    """x = (px, py, vx, vy), u = acceleration; rollout and adjoint on plain floats.

    The plan and the rollout are flat lists of floats (2 and 4 per step): turning those into
    arrays is what costs here, not the arithmetic.
    """

    def __init__(self, owner: ErgodicController, model: DoubleIntegrator) -> None:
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

    def step(self, inputs: _Inputs, weights: _Terms, shares: _Terms) -> ControlOutput:
        o = self.o
        dt, h = o.dt, o.horizon
        accel = self.model.accel
        u = self.u
        if not self.fresh:
            u += u[-2:]
            del u[:2]
        states = self._rollout(inputs.state)
        points = np.array(states[: 4 * h]).reshape(h, 4)[:, :2]
        g = o._forcing(points, weights, shares).tolist()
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
                fx += _barrier_gradient(x, o.lengths[0], band, w)
                fy += _barrier_gradient(y, o.lengths[1], band, w)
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
            fx0, fy0 = _fallback_direction(states[0], states[1], o.lengths)
            u[:] = [accel * fx0, accel * fy0] * h
        safe = _brake_double_integrator(self.model, inputs.state, u[0], u[1], dt, o.lengths)
        u[0], u[1] = safe
        self.fresh = False
        plan = np.array(self._rollout(inputs.state)[4:]).reshape(h, 4)
        return ControlOutput(np.array(safe), plan, np.array(u).reshape(h, 2))


class _UnicycleKernel:
    """x = (px, py, theta), u = (v, omega); rollout (exact arcs) and adjoint on plain floats.

    The plan is a flat list (v, omega per step), the rollout one of (x, y, theta, cos, sin).
    """

    def __init__(self, owner: ErgodicController, model: Unicycle) -> None:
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

    def step(self, inputs: _Inputs, weights: _Terms, shares: _Terms) -> ControlOutput:
        o = self.o
        dt, h = o.dt, o.horizon
        model = self.model
        u = self.u
        if not self.fresh:
            u += u[-2:]
            del u[:2]
        states = self._rollout(inputs.state)
        points = np.array(states[: 5 * h]).reshape(h, 5)[:, :2]
        g = o._forcing(points, weights, shares).tolist()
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
                fx += _barrier_gradient(x, o.lengths[0], band, w)
                fy += _barrier_gradient(y, o.lengths[1], band, w)
            rx += dt * fx
            ry += dt * fy
            omega = -(r10 * (c * rx + s * ry) + r11 * rt)
            if blend < 1.0:
                omega = (1.0 - blend) * u[2 * i + 1] + blend * omega
            u[2 * i] = speed
            u[2 * i + 1] = rate if omega > rate else (-rate if omega < -rate else omega)
        v0, w0 = _safe_unicycle(model, inputs.state, u[0], u[1], dt, o.lengths)
        u[0], u[1] = v0, w0
        self.fresh = False
        rolled = np.array(self._rollout(inputs.state)[5:]).reshape(h, 5)
        plan = rolled[:, :3].copy()
        # As `Unicycle.step` reports it: the heading wrapped to (-pi, pi].
        plan[:, 2] = np.arctan2(rolled[:, 4], rolled[:, 3])
        return ControlOutput(np.array((v0, w0)), plan, np.array(u).reshape(h, 2))


class _GenericKernel:
    """Any control-affine model through the `Dynamics` batch methods (slower, but general).

    The exploration coordinates must be the first two state components (as in every model
    here); walls are kept by the barrier alone.
    """

    def __init__(self, owner: ErgodicController) -> None:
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

    def step(self, inputs: _Inputs, weights: _Terms, shares: _Terms) -> ControlOutput:
        o = self.o
        model, dt, h = o.dynamics, o.dt, o.horizon
        if not self.fresh:
            self.u = np.concatenate([self.u[1:], self.u[-1:]])
        states = self._rollout(inputs.state)
        forcing = np.zeros((h, o.n))
        forcing[:, :2] = o._forcing(states[:h, :2], weights, shares)
        if o.barrier_weight > 0.0:
            for i in range(h):
                for axis in range(2):
                    forcing[i, axis] += _barrier_gradient(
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


# -- SMC ------------------------------------------------------------------------------------


class SMCController:
    """Spectral Multiscale Coverage, swarm form: u = -u_max B / |B|.

    B = sum_k Lambda_k S_k grad F_k(x) with S_k = W (c_k - phi_k) from the swarm's statistics.
    Other models turn the wanted direction into their controls: the unicycle turns toward it
    at full forward speed, the double integrator accelerates toward it at full acceleration.
    Walls: the same mirroring (single integrator), braking (double integrator) and escape
    circle (unicycle) as the ergodic controller, so the comparison is about the law only.
    """

    def __init__(self, basis: CosineBasis, dynamics: Dynamics, dt: float) -> None:
        self.basis = basis
        self.dynamics = dynamics
        self.dt = _check_positive("dt", dt)
        self.lengths = basis.lengths
        self._lam = basis.weights / basis.norms

    def reset(self) -> None:
        """SMC keeps no plan."""

    def direction(self, x: float, y: float, deviation: FloatArray) -> tuple[float, float]:
        wx, wy = self.basis.wave
        cx, cy = np.cos(x * wx), np.cos(y * wy)
        a = self._lam * deviation
        bx = float(-(wx * np.sin(x * wx)) @ a @ cy)
        by = float(cx @ a @ -(wy * np.sin(y * wy)))
        norm = math.hypot(bx, by)
        if norm <= 1e-300:
            return _fallback_direction(x, y, self.lengths)
        return -bx / norm, -by / norm

    def step(
        self,
        state: FloatArray,
        own_ck: FloatArray,
        own_weight: float,
        swarm_ck: FloatArray,
        swarm_weight: float,
        agents: int,
        phik: FloatArray,
    ) -> ControlOutput:
        model = self.dynamics
        inputs = _check_inputs(
            self.basis,
            model.state_dim,
            state,
            own_ck,
            own_weight,
            swarm_ck,
            swarm_weight,
            agents,
            phik,
        )
        s = inputs.state
        deviation = inputs.weight * (inputs.swarm - inputs.phik)
        dx, dy = self.direction(float(s[0]), float(s[1]), deviation)
        dt = self.dt
        if type(model) is SingleIntegrator:
            ux, uy, _, _ = _bounce(
                float(s[0]), float(s[1]), model.speed * dx, model.speed * dy, dt, self.lengths
            )
            control = np.array([ux, uy])
        elif type(model) is DoubleIntegrator:
            control = np.array(
                _brake_double_integrator(
                    model, s, model.accel * dx, model.accel * dy, dt, self.lengths
                )
            )
        elif type(model) is Unicycle:
            error = math.atan2(dy, dx) - float(s[2])
            error = math.atan2(math.sin(error), math.cos(error))
            omega = min(max(error / dt, -model.turn_rate), model.turn_rate)
            v, omega = _safe_unicycle(model, s, model.speed, omega, dt, self.lengths)
            control = np.array([v, omega])
        else:
            # A generic model: the wanted planar direction pushed through h(x) at full speed.
            hmat = model.control_matrix(s[None, :])[0]
            raw = hmat[:2].T @ np.array([dx, dy])
            control = model.full_speed(model.saturate(raw[None, :]), s[None, :])[0]
        plan = model.step(s, control, dt)[None, :]
        return ControlOutput(control, np.asarray(plan, dtype=np.float64), control[None, :].copy())
