"""Scenario files: a swarm, a network, and a timeline of what happens to them.

A scenario is TOML (see `tools/scenarios/*.toml` for the built-in ones). Positions are in
workspace units; times in seconds from the start. Timeline actions:

- `event`: an EE or DD is found (`id`, `kind`, `position`, optional `sigma`, `weight`)
- `convert`: an event changes kind (`id`, `to`), e.g. an EE turns out to be a DD
- `clear`: an event is cleared (`id`)
- `command`: an operator sends regions (`operator`, `id`, `regions` of `points` / `polygon`)
- `clear_command`: an operator clears its regions (`operator`)
- `drop` / `join`: an agent goes silent (network or power) / comes back (`agent`)
- `stall`: an agent's controller (`agent`; without one, every agent's) is starved of CPU for
  `for_s` seconds: it neither ticks nor reads its messages, while its vehicle drives on under
  the last command (with `--daemons` the process is stopped, SIGSTOP, and continued)

Task-changing actions (all but drop, join and stall) start a new phase for the figures and summary,
unless the entry says `phase = false`; `phase = "name"` names it.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from swarmd import defaults
from tools.errors import ScenarioError
from tools.sim import tomlfiles

Point = tuple[float, float]
TASK_ACTIONS = {"event", "convert", "clear", "command", "clear_command"}


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DynamicsSpec(Strict):
    model: Literal["single_integrator", "double_integrator", "unicycle"] = "single_integrator"
    speed: float = Field(1.0, gt=0)
    accel: float | None = Field(None, gt=0)
    turn_rate: float | None = Field(None, gt=0)
    min_speed: float | None = None

    def limits(self) -> dict[str, float]:
        out = {"speed": self.speed}
        for name in ("accel", "turn_rate", "min_speed"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out


class AgentSpec(Strict):
    id: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
    role: str | None = None
    dynamics: DynamicsSpec | None = None
    start: Point | None = None
    heading: float = 0.0
    join_at: float = Field(0.0, ge=0)


class SwarmSpec(Strict):
    count: int = Field(0, ge=0, le=64)
    role: str = "explorer"
    dynamics: DynamicsSpec = DynamicsSpec()
    prefix: str = "a"


class NetworkSpec(Strict):
    """The simulated network; the defaults are the deployed one (`swarmd.defaults`).

    delay: one-way seconds; loss: probability that one message to one receiver is lost;
    timeout: seconds after which a silent peer stops counting; ck_rate: c_k messages per
    second per agent.
    """

    delay: float = Field(defaults.NETWORK_DELAY_S, ge=0)
    loss: float = Field(defaults.NETWORK_LOSS, ge=0, lt=1)
    timeout: float = Field(defaults.PEER_TIMEOUT_S, gt=0)
    ck_rate: float = Field(defaults.CK_PUBLISH_HZ, gt=0)


class WorkspaceSpec(Strict):
    width: float = Field(1.0, gt=0)
    height: float = Field(1.0, gt=0)


class PlannerSpec(Strict):
    """The local planner (`agents.local_planner`) in a scenario's robots. Off by default:
    the built-in scenarios are the paper's unit field (1 m x 1 m at 1 m/s), where the
    planner's physical clearances (a 1 m separation, a 0.3 m body) leave no room to move;
    a scenario on a real field size turns it on (`swarmctl bench ground` does)."""

    enabled: bool = False
    min_separation_m: float = Field(1.0, ge=0, le=100)
    robot_radius_m: float = Field(0.3, ge=0, le=10)


class RegionEntry(Strict):
    points: tuple[Point, ...] | None = None
    polygon: tuple[Point, ...] | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> RegionEntry:
        if (self.points is None) == (self.polygon is None):
            raise ValueError("a region has exactly one of points or polygon")
        return self


# A scenario is at most a day long and a stall at most an hour: bounds a typo cannot pass.
MAX_STEP_AT_S = 86_400.0
MAX_STALL_S = 3_600.0


class Step(Strict):
    at: float = Field(ge=0, le=MAX_STEP_AT_S)
    do: Literal["event", "convert", "clear", "command", "clear_command", "drop", "join", "stall"]
    id: str | None = None
    kind: Literal["ee", "dd"] | None = None
    to: Literal["ee", "dd"] | None = None
    position: Point | None = None
    sigma: tuple[float, float] = (0.01, 0.01)
    weight: float = Field(1.0, gt=0)
    operator: str = "operator"
    regions: tuple[RegionEntry, ...] = ()
    agent: str | None = None
    for_s: float | None = Field(None, gt=0, le=MAX_STALL_S)
    phase: bool | str = True

    @model_validator(mode="after")
    def _fields_for_action(self) -> Step:
        need = {
            "event": ("id", "kind", "position"),
            "convert": ("id", "to"),
            "clear": ("id",),
            "command": ("id",),
            "drop": ("agent",),
            "join": ("agent",),
            "stall": ("for_s",),
        }.get(self.do, ())
        missing = [name for name in need if getattr(self, name) is None]
        if missing:
            raise ValueError(f"'{self.do}' at t={self.at} needs {', '.join(missing)}")
        if self.do == "command" and not self.regions:
            raise ValueError(f"'command' at t={self.at} needs at least one region")
        return self

    @property
    def starts_phase(self) -> bool:
        return self.do in TASK_ACTIONS and self.phase is not False

    @property
    def phase_name(self) -> str:
        if isinstance(self.phase, str):
            return self.phase
        label = {
            "event": f"{self.kind} {self.id} found",
            "convert": f"{self.id} -> {self.to}",
            "clear": f"{self.id} cleared",
            "command": f"region {self.id}",
            "clear_command": f"{self.operator} clears",
        }
        return label.get(self.do, self.do)


class Scenario(Strict):
    name: str
    description: str = ""
    duration: float = Field(60.0, gt=0)
    dt: float = Field(1.0 / defaults.RATE_HZ, gt=0, le=1)
    seed: int = 0
    k: int = Field(defaults.K, ge=1, le=32)
    memory: float | None = Field(defaults.MEMORY_S, gt=0)
    controller: Literal["ergodic", "smc"] = "ergodic"
    workspace: WorkspaceSpec = WorkspaceSpec()
    planner: PlannerSpec = PlannerSpec()
    network: NetworkSpec = NetworkSpec()
    swarm: SwarmSpec = SwarmSpec()
    agents: tuple[AgentSpec, ...] = ()
    timeline: tuple[Step, ...] = ()
    benchmark: bool = False

    @model_validator(mode="after")
    def _agents_exist(self) -> Scenario:
        names = {a.id for a in self.agents} | {
            f"{self.swarm.prefix}{i + 1}" for i in range(self.swarm.count)
        }
        if not names:
            raise ValueError("a scenario needs at least one agent (swarm.count or [[agents]])")
        for step in self.timeline:
            if step.agent is not None and step.agent not in names:
                raise ValueError(f"timeline at t={step.at}: unknown agent {step.agent!r}")
        return self

    def with_agents(self, count: int) -> Scenario:
        """The same scenario with `count` generated agents (benchmark targets' --agents N)."""
        if count < 1:
            raise ValueError(f"--agents must be >= 1, got {count}")
        return self.model_copy(
            update={"swarm": self.swarm.model_copy(update={"count": count}), "agents": ()}
        )


def with_stalls(scenario: Scenario, specs: list[str]) -> Scenario:
    """`scenario` with `stall` steps from "AT:FOR[:AGENT]" (seconds; no agent: every agent).

    Raises ValueError naming the spec that is not of that form or names an unknown agent.
    """
    steps = []
    for spec in specs:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"{spec!r} is not AT:FOR or AT:FOR:AGENT")
        try:
            at, length = float(parts[0]), float(parts[1])
            steps.append(
                Step(
                    at=at,
                    do="stall",
                    for_s=length,
                    agent=parts[2] if len(parts) == 3 else None,
                )
            )
        except (ValueError, ValidationError) as err:
            raise ValueError(f"{spec!r}: {str(err).splitlines()[0]}") from None
    try:
        return Scenario.model_validate(
            {**scenario.model_dump(), "timeline": (*scenario.timeline, *steps)}
        )
    except ValidationError as err:
        raise ValueError(err.errors()[0]["msg"]) from None


def builtin_names() -> list[str]:
    return tomlfiles.builtin_names("tools.sim")


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path. Raises ScenarioError in one line."""
    data, source = tomlfiles.read_toml(name_or_path, "tools.sim", ScenarioError)
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "scenario"
        raise ScenarioError(f"{source}: {where}: {first['msg']}") from None
