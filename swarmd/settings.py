"""What one robot's core is configured with (`CoreSettings`): data only, no behaviour."""

from __future__ import annotations

from dataclasses import dataclass, field

from agents.dynamics import Dynamics
from agents.roles import Role
from swarmd import defaults, rate_limits
from swarmd.workspace import Workspace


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

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


__all__ = ["CoreSettings"]
