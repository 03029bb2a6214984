"""The paper's decentralized ergodic controller in receding-horizon form.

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
statistics alone, see `PeerNews`). The adjoint is the paper's equation with the
horizon-integrated deviation M_k(t) = int_t^T S_k in place of the constant (c_k - phi_k):

    rho' = -sum_k Lambda_k M_k(t) dF_k/dx - df/dx^T rho,   rho(T) = 0,
    u*   = -R^-1 h(x)^T rho,

integrated backward over the plan with the forcing sampled at the start of each step, so that
rho(t) includes the forcing at the agent's current position (with the horizon 1 this is
exactly SMC's direction). The control is then applied at the vehicle's full speed.

The SMC baseline lives in `agents.smc`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.checks import (
    check_count,
    check_inputs,
    check_nonnegative,
    check_positive,
    finite_array,
)
from agents.control import ControlOutput
from agents.dynamics import DoubleIntegrator, Dynamics, SingleIntegrator, Unicycle
from agents.forcing import Forcing
from agents.kernels import (
    DoubleIntegratorKernel,
    GenericKernel,
    Kernel,
    SingleIntegratorKernel,
    UnicycleKernel,
)
from agents.peer_estimate import PeerNews

__all__ = ["DEFAULTS", "GENERIC_DEFAULTS", "ErgodicController", "inverse_weight"]

DEFAULTS: dict[str, dict[str, float]] = {
    # horizon: steps; barrier: weight in units of the normalized ergodic forcing.
    SingleIntegrator.name: {
        "horizon": 3,
        "barrier_weight": 0.0,
        "R": 1.0,
        "peer_prediction": 2.5,
        "max_turn": 120.0,
        # Measured on `swarmctl bench coverage` (module docstring of ErgodicController).
        "current_weight": 1.0,
        "plan_gain": 0.0,
    },
    # Not measured for these models: the trapezoid's weight, no use of peers_ahead.
    DoubleIntegrator.name: {
        "horizon": 8,
        "barrier_weight": 30.0,
        "R": 1.0,
        "peer_prediction": 1.6,
        "plan_gain": 0.0,
    },
    Unicycle.name: {
        "horizon": 8,
        "barrier_weight": 30.0,
        "R": 0.003,
        # Over a turn (10): covers better; the planner holds separation under it (#16).
        "peer_prediction": 10.0,
        "plan_gain": 0.0,
    },
}
GENERIC_DEFAULTS = {
    "horizon": 8,
    "barrier_weight": 30.0,
    "R": 1.0,
    "peer_prediction": 1.6,
    "plan_gain": 0.0,
}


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
    - Others at their rate over the last tick (`PeerNews`), gain 1: 0.51 / 0.15 / 0.37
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

    At the deployed settings (`swarmd.defaults`: c_k every 0.6 s with a 12-tick intended path,
    50 ms delay, 5 % loss, 60 s memory), N = 6, 60 s, seeds 0-9, scored by an independent
    metric against a centralized SMC oracle (`swarmctl bench coverage`), geometric mean over
    the three targets of E / E_oracle: c_k only, trapezoid weight: 5.2 (at 2 Hz); c_k only,
    current sample at full weight: 5.9; shared paths in the swarm's running sum (agents'
    `SwarmSum`), trapezoid: 1.37; plus the current sample at full weight
    (`current_weight` 1): 1.14 [95% CI 0.90, 1.44] (1.5: 1.31); planning against the peers'
    shared paths directly (`plan_gain` 1 / 1.6 on `peers_ahead`) instead of `PeerNews`: 1.53 /
    1.21, so it is off by default; the gain on `PeerNews` (`peer_prediction`) 1 / 1.6 / 2.5 /
    4: 1.8 / 1.30 / 1.04 / 1.15 (2.5 is the default; 1.6 was tuned with exact sharing). Runs
    that differ only in floating-point summation order differ by up to 20 % in these means:
    single runs are chaotic.

    The largest step after those was the statistics' memory, not the law: with a 60 s memory
    over a 60 s run the swarm forgets a third of what it covered first, which the metric and
    the oracle still count. Memory 300 s (the default since): 1.04 -> 0.74 [95% CI 0.55,
    1.01] (uniform 0.69, bimodal 0.58, ee-dd 1.02; E / E_same-information 0.42 / 0.27 /
    0.69); no memory at all: 0.72. N = 12 (seeds 0-9): 0.69 [0.52, 0.90] (0.73 / 0.45 /
    1.00; was 1.37 over 5 seeds with the 60 s memory). Statistics gathered before the task
    (daemons that run before the target is out) are the same kind of debt: 3 s under the
    uniform target before ee-dd made E 15x the oracle's.

    Unicycles predict the others over a turn, not over the plan (`peer_prediction` 10).
    At 10 `swarmctl bench ground` seed 7 with the zones once brought two rovers 0.675 m
    apart: the local planner held a peer at the end of its shared path, a stop it never
    made (`agents.peer_motion`; fixed, the path goes on as its last step went). Since,
    at 10: 0 pairs under the 1.0 m separation on that bench.
    The others' term in S_k(t_j) is what they add over gain x (t_j - t_0) seconds, so a
    gain of 1 predicts them over the plan only (8 ticks, 0.8 s). A unicycle's
    control commits it for longer than that: at the rovers' 0.8 rad/s a turn away takes 2-4 s
    (90-180 degrees), and meanwhile the others go on adding where they are. With the gain
    1.6 two rovers that reach the same deficit from two sides both see it unfilled until
    they are 2-5 m apart, closer than the basis resolves (half its shortest wave is 5.6 m on
    the 50 m field), and then drive on side by side (replica seed 1: a south-west corner at
    20-30 s, a pair within 5 m on 26 % of the ticks against the oracle's 8 %). So the gain
    should be of the order of the turn's time over the plan's, 5-10 (at 10, the plan's steps
    count 0-7 s of the others, 3.5 s on average); the measurements pick 10. On the MAVLink
    rover's replica (`python -m tools.bench.ground_mavlink --vehicle replica`, 3 rovers,
    120 s, uniform; geometric means of E/E_oracle at the end / over the second half,
    `late`), seeds 0-7 and 8-15: gain 1.6: 1.36 / 1.06 and 0.87 / 1.22; 4: 1.20 / 0.77
    (seeds 0-7); 6: 1.01 / 0.67 and 0.89 / 0.77; 10: 0.88 / 0.70 and 0.72 / 0.57. Ticks
    with a close pair (0.1 units, 5 m on the 50 m field) over seeds 0-7: 9.2 % at 1.6,
    0.7 % at 10, the oracle's 4.9 %. The single integrator turns within a tick and keeps its
    own 2.5.

    Parameters (defaults per model in `DEFAULTS`)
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
    current_weight: the weight, in units of dt, of the agent's current sample in its own
        statistics along the horizon (0.5 is the trapezoid's; 1 counts it fully, so the agent
        is pushed away from where it is now as strongly as from where it was), >= 0.5.
    plan_gain: the gain on the others' contribution predicted from their shared paths
        (`peers_ahead`; 0 = ignore them and use `peer_prediction`).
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
        current_weight: float | None = None,
        plan_gain: float | None = None,
    ) -> None:
        self.basis = basis
        self.dynamics = dynamics
        self.dt = check_positive("dt", dt)
        defaults = DEFAULTS.get(dynamics.name, GENERIC_DEFAULTS)
        self.horizon = check_count(
            "horizon", defaults["horizon"] if horizon is None else horizon, 1
        )
        weight = defaults["barrier_weight"] if barrier_weight is None else barrier_weight
        self.barrier_weight = check_nonnegative("barrier_weight", weight)
        self.barrier_band = check_nonnegative("barrier_band", barrier_band)
        self.blend = float(blend)
        if not (math.isfinite(self.blend) and 0.0 < self.blend <= 1.0):
            raise ValueError(f"blend must lie in (0, 1], got {blend!r}")
        gain = defaults["peer_prediction"] if peer_prediction is None else peer_prediction
        self.peer_prediction = check_nonnegative("peer_prediction", gain)
        turn = defaults.get("max_turn", 180.0) if max_turn is None else max_turn
        self.max_turn = math.radians(check_positive("max_turn", turn))
        self._news = PeerNews(basis, self.dt)
        self.n = dynamics.state_dim
        self.m = dynamics.control_dim
        self.R_inv = inverse_weight(defaults["R"] if R is None else R, self.m)
        self.lengths = basis.lengths
        current = defaults.get("current_weight", 0.5) if current_weight is None else current_weight
        self.current_weight = check_nonnegative("current_weight", current)
        if self.current_weight < 0.5:
            raise ValueError(f"current_weight must be >= 0.5 (the trapezoid's), got {current!r}")
        self._current_extra = (self.current_weight - 0.5) * self.dt
        plan_gain = defaults.get("plan_gain", 1.0) if plan_gain is None else plan_gain
        self.plan_gain = check_nonnegative("plan_gain", plan_gain)
        self.forcing = Forcing(basis, self.dt, self.horizon, self.current_weight - 0.5)
        if type(dynamics) is SingleIntegrator:
            self._kernel: Kernel = SingleIntegratorKernel(self, dynamics)
        elif type(dynamics) is DoubleIntegrator:
            self._kernel = DoubleIntegratorKernel(self, dynamics)
        elif type(dynamics) is Unicycle:
            self._kernel = UnicycleKernel(self, dynamics)
        else:
            self._kernel = GenericKernel(self)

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
        peers_ahead: FloatArray | None = None,
    ) -> ControlOutput:
        """One tick; see `Controller.step`. Called once per dt (the peers' rate assumes it).

        With `peers_ahead` the others are predicted to add at that rate (their shared paths)
        with gain `plan_gain`; without it, at their rate over their latest news (`PeerNews`).
        """
        inputs = check_inputs(
            self.basis, self.n, state, own_ck, own_weight, swarm_ck, swarm_weight, agents, phik
        )
        forcing = self.forcing
        forcing.load(inputs)
        weight = inputs.weight
        n_others = inputs.agents - 1
        # S_k now = W (swarm - phi); each second of this agent's is owed phi_k, ...
        weights = (weight, -(weight + self._current_extra), 0.0)
        shares = (0.0, -1.0, 0.0)
        news = self._news.update(inputs, forcing.rate_row)
        if peers_ahead is not None and n_others > 0 and self.plan_gain > 0.0:
            ahead = finite_array("peers_ahead", peers_ahead, self.basis.shape)
            np.multiply(ahead.reshape(-1), self._news.norms, out=forcing.rate_row)
            c = self.plan_gain * n_others
            shares = (0.0, -(1.0 + c), c)
        elif news and self.peer_prediction > 0.0:
            # ... and each other agent is predicted to go on adding at its recent rate.
            c = self.peer_prediction * n_others
            shares = (0.0, -(1.0 + c), c)
        return self._kernel.step(inputs, weights, shares)


def inverse_weight(R: object, m: int) -> FloatArray:
    array = np.asarray(R, dtype=np.float64)
    if array.ndim == 0:
        array = np.eye(m) * check_positive("R", float(array))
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
