"""What one robot's core is configured with (`CoreSettings`): data only, no behaviour."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from agents.dynamics import Dynamics
from agents.roles import Role
from swarmd import defaults, rate_limits
from swarmd.workspace import Workspace

if TYPE_CHECKING:
    from swarmd.config import DaemonConfig


@dataclass(frozen=True)
class CoreSettings:
    swarm: str
    agent: str
    role: Role
    dynamics: Dynamics
    workspace: Workspace
    k: int = defaults.K
    rate_hz: float = defaults.RATE_HZ
    ck_publish_hz: float = defaults.CK_PUBLISH_HZ
    peer_timeout: float = defaults.PEER_TIMEOUT_S
    memory: float | None = defaults.MEMORY_S
    plan_points: int = defaults.PLAN_POINTS
    controller: str = "ergodic"
    use_liveliness: bool = True
    controller_options: dict[str, float] = field(default_factory=dict)
    state_publish_hz: float = 10.0
    sync_period: float = 10.0
    """Seconds between two anti-entropy fetches when nothing else asks for one."""
    trust_anchor: str | None = None
    """The swarm CA certificate (PEM) that signs every originator's key; None: the swarm
    runs unsigned (a local simulation)."""
    clock_offset: float = 0.0
    """Wall clock minus the shell's monotonic clock at start (s); every tick refines it.
    Certificate validity is judged on the wall clock."""
    event_rate_hz: float = rate_limits.EVENT_RATE_HZ
    """Events one origin may push per second, sustained (`swarmd.rate_limits`)."""
    event_burst: float = rate_limits.EVENT_BURST
    command_rate_hz: float = rate_limits.COMMAND_RATE_HZ
    """Commands one operator may push per second, sustained."""
    command_burst: float = rate_limits.COMMAND_BURST
    control_rate_hz: float = rate_limits.CONTROL_RATE_HZ
    """Control requests one operator may send per second, sustained."""
    control_burst: float = rate_limits.CONTROL_BURST

    no_go_zones: tuple[tuple[tuple[float, float], ...], ...] = ()
    """No-go polygons from the config (workspace units), each at least 3 vertices; the
    operator's run-time zones join them in `AgentCore.no_go_zones()`."""
    local_planner: bool = True
    """Run the controller's control through the local planner (zones, edges, separation)."""
    min_separation_m: float = 1.0
    """Least distance between two robots' centres (m)."""
    robot_radius_m: float = 0.3
    """The robot's body, kept clear of the edges and the zones (m)."""
    planner_margin_m: float = 0.1
    """Slack added to every clearance the planner keeps (m)."""
    yield_margin_m: float = 0.3
    """Extra room a robot keeps from a peer with the right of way (m)."""
    decel_mps2: float = 1.2
    """The vehicle's braking limit (m/s/s), as `[vehicle.model] decel_max`."""
    skid_steer: bool = False
    """Plan for skid-steer mixing (a turn takes forward speed away)."""
    planner_horizon_s: float = 2.0
    dd_keep_out_sigmas: float = 1.5
    """The local planner keeps out of this many standard deviations around every active DD
    (`swarmd.zones.dd_keep_outs`, bounded to a quarter of the field); 0: only the target
    repels."""

    def __post_init__(self) -> None:
        for name in (
            "min_separation_m",
            "robot_radius_m",
            "planner_margin_m",
            "yield_margin_m",
            "dd_keep_out_sigmas",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("decel_mps2", "planner_horizon_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        zones = []
        for index, zone in enumerate(self.no_go_zones):
            if len(zone) < 3 or not all(
                len(p) == 2 and all(math.isfinite(c) for c in p) for p in zone
            ):
                raise ValueError(
                    f"no_go_zones[{index}] must be at least 3 finite (x, y) vertices, got {zone!r}"
                )
            zones.append(tuple((float(p[0]), float(p[1])) for p in zone))
        # Tuples of floats whatever came in (JSON lists): settings compare equal after a trip.
        object.__setattr__(self, "no_go_zones", tuple(zones))

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @classmethod
    def from_config(
        cls,
        config: DaemonConfig,
        *,
        workspace: Workspace | None = None,
        trust_anchor: str | None = None,
        clock_offset: float = 0.0,
    ) -> CoreSettings:
        """The settings a daemon's core runs with, every field read from `config`.

        `workspace`: the one the shell built from `config.workspace` (built here if None);
        `trust_anchor`: the swarm CA's PEM, read by the shell (None: unsigned);
        `clock_offset`: wall minus monotonic clock at start (s). `NOT_FROM_CONFIG` names the
        fields that keep their defaults, and why.

        Raises:
            KeyError: `config.role` is not in the config's role table.
            ValueError: a planner value is out of range (see `__post_init__`).
        """
        if workspace is None:
            workspace, _ = config.workspace.build()
        loop, limits, planner = config.loop, config.limits, config.planner
        return cls(
            swarm=config.swarm,
            agent=config.agent,
            role=config.role_table()[config.role],
            dynamics=config.dynamics.build(workspace),
            workspace=workspace,
            k=config.k,
            rate_hz=loop.rate_hz,
            ck_publish_hz=loop.ck_publish_hz,
            peer_timeout=loop.peer_timeout_s,
            memory=config.memory_s,
            controller=config.controller,
            controller_options=config.controller_options.as_kwargs(),
            state_publish_hz=loop.state_publish_hz,
            sync_period=loop.sync_period_s,
            trust_anchor=trust_anchor,
            clock_offset=clock_offset,
            event_rate_hz=limits.events_per_s,
            event_burst=limits.event_burst,
            command_rate_hz=limits.commands_per_s,
            command_burst=limits.command_burst,
            control_rate_hz=limits.control_per_s,
            control_burst=limits.control_burst,
            no_go_zones=config.no_go_zones(),
            local_planner=planner.enabled,
            min_separation_m=planner.min_separation_m,
            robot_radius_m=planner.robot_radius_m,
            planner_margin_m=planner.margin_m,
            yield_margin_m=planner.yield_margin_m,
            planner_horizon_s=planner.horizon_s,
            dd_keep_out_sigmas=planner.dd_keep_out_sigmas,
            decel_mps2=config.vehicle.model.decel_max,
        )


NOT_FROM_CONFIG: dict[str, str] = {
    "use_liveliness": "a daemon always watches Zenoh liveliness (False only in-process)",
    "plan_points": "no config key: every daemon plans with the default",
    "skid_steer": (
        "[vehicle.model] skid_steer defaults to True for every vehicle, the simulated ones "
        "too: reading it would change the planner of every sim fleet (left to the planner's "
        "owner); for MAVLink rovers alone it was measured no better (the replica, seeds 0-7 "
        "x 3: E/E_oracle 1.14 -> 1.31, second half 0.97 -> 0.97; notes/h-mavcov-round4.md)"
    ),
}
"""The `CoreSettings` fields `from_config` leaves at their defaults, each with its reason."""


__all__ = ["NOT_FROM_CONFIG", "CoreSettings"]
