"""Fault scenarios: a swarm of daemons and a timeline of what the network does to it.

A scenario is TOML (built-in ones in `tools/partition/scenarios/`)::

    name = "split-heal"
    agents = 4                     # named a1..aN
    duration = 20.0                # seconds of timeline after the mesh first formed
    [[timeline]]
    at = 3.0
    do = "split"
    groups = [["a1", "a2"], ["a3", "a4"]]   # or groups = "halves"

Actions (`do`) and their fields:

- `split` (`groups`): agents hear only their own group; `isolate` (`agent`): a group of one
- `oneway` (`src`, `dst`): `dst` stops hearing `src`, `src` still hears `dst`
- `shape` (`agent`, `loss` %, `delay_ms`, `jitter_ms`): tc netem on both directions of the
  agent's link (loss alone falls back to a random packet filter when the kernel lacks netem)
- `flap` (`agent`, `period_s`, `down_s`): the agent's link goes down for `down_s` every
  `period_s` until the next `heal`
- `kill` (`agent`): SIGKILL; `stop` (`agent`): SIGTERM; `restart` (`agent`): start it again
- `heal`: remove every filter, qdisc and flap
- `event` (`agent`, `kind`, `position`, optional `id`): an operator next to `agent` reports
  an EE/DD, from inside that agent's namespace
- `command` (`agent`, `polygon`, optional `id`, `operator`): an operator next to `agent` sets
  a coverage region

The same steps can be given on the command line as text, e.g. `"3 split a1,a2/a3,a4"`,
`"3 oneway a1>a2"`, `"3 shape a2 loss=20 delay=40 jitter=10"`, `"3 flap a1 period=2 down=1"`,
`"3 event a1 ee 0.3,0.4"`, `"3 command a3 0.1,0.1 0.4,0.1 0.4,0.4"`, `"9 heal"`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from tools.errors import ScenarioError
from tools.sim import tomlfiles

Identifier = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
Action = Literal[
    "split",
    "isolate",
    "oneway",
    "shape",
    "flap",
    "kill",
    "stop",
    "restart",
    "heal",
    "event",
    "command",
]
NETWORK_ACTIONS = frozenset({"split", "isolate", "oneway", "shape", "flap", "heal"})
STEP_KINDS: tuple[str, ...] = Action.__args__  # type: ignore[attr-defined]
MEASURES = ("separated", "joined", "events", "commands")
"""What a step's times measure (`tools.partition.report.mark_times`)."""


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Step(Strict):
    at: float = Field(ge=0)
    do: Action
    agent: Identifier | None = None
    groups: tuple[tuple[Identifier, ...], ...] | Literal["halves"] | None = None
    src: Identifier | None = None
    dst: Identifier | None = None
    mode: Literal["drop", "reject"] = "drop"
    """How a cut link behaves: packets vanish, or TCP is answered with a reset."""
    loss: float = Field(0.0, ge=0, le=100)
    delay_ms: float = Field(0.0, ge=0, le=10000)
    jitter_ms: float = Field(0.0, ge=0, le=10000)
    period_s: float = Field(2.0, gt=0)
    down_s: float = Field(1.0, gt=0)
    id: Identifier | None = None
    kind: Literal["ee", "dd"] = "ee"
    position: tuple[float, float] | None = None
    polygon: tuple[tuple[float, float], ...] | None = None
    operator: Identifier | None = None

    @model_validator(mode="after")
    def _fields_for_action(self) -> Step:
        needs: dict[str, tuple[str, ...]] = {
            "split": ("groups",),
            "isolate": ("agent",),
            "oneway": ("src", "dst"),
            "shape": ("agent",),
            "flap": ("agent",),
            "kill": ("agent",),
            "stop": ("agent",),
            "restart": ("agent",),
            "event": ("agent", "position"),
            "command": ("agent", "polygon"),
        }
        missing = [f for f in needs.get(self.do, ()) if getattr(self, f) is None]
        if missing:
            raise ValueError(f"'{self.do}' at t={self.at:g} needs {', '.join(missing)}")
        if self.do == "shape" and not (self.loss or self.delay_ms or self.jitter_ms):
            raise ValueError(f"'shape' at t={self.at:g} needs loss, delay_ms or jitter_ms")
        if self.do == "flap" and self.down_s >= self.period_s:
            raise ValueError(f"'flap' at t={self.at:g}: down_s must be shorter than period_s")
        if self.do == "oneway" and self.src == self.dst:
            raise ValueError(f"'oneway' at t={self.at:g}: src and dst must differ")
        if self.polygon is not None and len(self.polygon) < 3:
            raise ValueError(f"'command' at t={self.at:g}: a polygon needs 3 vertices")
        return self

    def agents_named(self) -> set[str]:
        names = {n for n in (self.agent, self.src, self.dst) if n is not None}
        if isinstance(self.groups, tuple):
            names.update(a for group in self.groups for a in group)
        return names

    def resolved_groups(self, agents: list[str]) -> list[list[str]]:
        if self.groups == "halves":
            half = (len(agents) + 1) // 2
            return [agents[:half], agents[half:]]
        assert isinstance(self.groups, tuple)
        return [list(g) for g in self.groups]

    def describe(self) -> str:
        cut = " (reject)" if self.mode == "reject" else ""
        if self.do == "split":
            groups = (
                "halves"
                if not isinstance(self.groups, tuple)
                else " | ".join(",".join(g) for g in self.groups)
            )
            return f"split {groups}{cut}"
        if self.do == "isolate":
            return f"isolate {self.agent}{cut}"
        if self.do == "oneway":
            return f"oneway: {self.dst} stops hearing {self.src}{cut}"
        if self.do == "shape":
            return (
                f"shape {self.agent} loss={self.loss:g}% delay={self.delay_ms:g}ms "
                f"jitter={self.jitter_ms:g}ms"
            )
        if self.do == "flap":
            return f"flap {self.agent} down {self.down_s:g}s every {self.period_s:g}s"
        if self.do == "event":
            return f"event {self.kind} from {self.agent}'s side"
        if self.do == "command":
            return f"command from {self.agent}'s side"
        return f"{self.do} {self.agent}" if self.agent else self.do


class Scenario(Strict):
    name: str = "partition"
    swarm: Identifier = "part"
    agents: int = Field(4, ge=1, le=64)
    duration: float = Field(20.0, gt=0)
    lease_ms: int = Field(1000, ge=100, le=60000)
    rate_hz: float = Field(10.0, gt=0, le=100)
    ck_publish_hz: float = Field(2.0, gt=0, le=100)
    state_publish_hz: float = Field(10.0, gt=0, le=100)
    peer_timeout_s: float = Field(2.0, gt=0)
    sync_period_s: float = Field(10.0, gt=0)
    settle_timeout_s: float = Field(30.0, gt=0)
    final_settle_s: float = Field(10.0, ge=0)
    half_connected_limit_s: float | None = Field(None, gt=0)
    dial: Literal["all", "ordered"] = "ordered"
    """Whom each daemon dials: every other agent, or only those after it in a1..aN (so
    each pair has exactly one dialling side)."""
    zenoh: dict[str, Any] = Field(default_factory=dict)
    """Zenoh settings merged over the daemons' own (and the harness's sessions'), to try a
    transport setting without changing the daemon; empty runs the daemon as shipped."""
    promises: dict[str, float] = Field(default_factory=dict)
    """Bounds the run must meet, seconds, each named ``<step>.<measure>`` (e.g.
    ``"split.separated" = 2.0``: every daemon saw the split within 2 s; ``"event.events"``:
    an event reached its side; ``"heal.events"``: everyone had it after the heal), or
    ``"loop.missed_ticks"``, the most ticks any daemon's loop may miss in a row."""
    timeline: tuple[Step, ...] = ()

    @field_validator("promises")
    @classmethod
    def _known_promises(cls, value: dict[str, float]) -> dict[str, float]:
        for name, bound in value.items():
            step, _, measure = name.partition(".")
            known = (step, measure) == ("loop", "missed_ticks") or (
                step in STEP_KINDS and measure in MEASURES
            )
            if not known:
                raise ValueError(
                    f"promise {name!r}: expected <step>.<measure> with a step among "
                    f"{', '.join(STEP_KINDS)} and a measure among {', '.join(MEASURES)}, "
                    "or loop.missed_ticks"
                )
            if not 0 <= bound < 1e6:
                raise ValueError(f"promise {name!r}: bound {bound} must be in [0, 1e6)")
        return value

    @property
    def agent_ids(self) -> list[str]:
        return [f"a{i + 1}" for i in range(self.agents)]

    @property
    def half_limit(self) -> float:
        """How long a pair may be half-connected: detection takes up to a lease plus the
        peer timeout on one side, a few lease periods on top is the promise."""
        if self.half_connected_limit_s is not None:
            return self.half_connected_limit_s
        return self.peer_timeout_s + 3 * self.lease_ms / 1000

    @model_validator(mode="after")
    def _steps_name_known_agents(self) -> Scenario:
        known = set(self.agent_ids)
        for step in self.timeline:
            unknown = sorted(step.agents_named() - known)
            if unknown:
                raise ValueError(
                    f"'{step.do}' at t={step.at:g} names {', '.join(unknown)}, "
                    f"not among {self.agent_ids[0]}..{self.agent_ids[-1]}"
                )
            if step.at > self.duration:
                raise ValueError(
                    f"'{step.do}' at t={step.at:g} is after the duration {self.duration:g}"
                )
        return self

    def with_agents(self, count: int) -> Scenario:
        return _validate({**self.model_dump(), "agents": count}, f"--agents {count}")

    def with_steps(self, steps: list[Step], duration: float | None) -> Scenario:
        data = self.model_dump()
        data["timeline"] = [s.model_dump() for s in (*self.timeline, *steps)]
        if duration is not None:
            data["duration"] = duration
        elif steps:
            data["duration"] = max(self.duration, max(s.at for s in steps) + 5.0)
        return _validate(data, "steps")


def _first_error(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    message = first["msg"].removeprefix("Value error, ")
    return f"{where}: {message}" if where else message


def _validate(data: object, source: str) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(f"{source}: {_first_error(err)}") from None


def builtin_names() -> list[str]:
    return tomlfiles.builtin_names("tools.partition")


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name (e.g. "split-heal"), or a TOML file."""
    data, source = tomlfiles.read_toml(name_or_path, "tools.partition", ScenarioError)
    return _validate(data, source)


def _point(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise ScenarioError(f"expected X,Y, got {text!r}")
    try:
        return (float(parts[0]), float(parts[1]))
    except ValueError:
        raise ScenarioError(f"expected X,Y, got {text!r}") from None


def parse_step(text: str) -> Step:
    """A timeline step from its one-line form, e.g. "3 split a1,a2/a3,a4"."""
    words = text.split()
    if len(words) < 2:
        raise ScenarioError(f"step {text!r}: expected 'AT ACTION [ARGS]'")
    try:
        at = float(words[0])
    except ValueError:
        raise ScenarioError(f"step {text!r}: {words[0]!r} is not a time in seconds") from None
    do, args = words[1], words[2:]
    data: dict[str, object] = {"at": at, "do": do}
    options = {k: v for k, _, v in (a.partition("=") for a in args if "=" in a)}
    plain = [a for a in args if "=" not in a]
    try:
        if do == "split":
            if not plain:
                raise ScenarioError(f"step {text!r}: split needs groups like a1,a2/a3,a4")
            data["groups"] = (
                "halves" if plain[0] == "halves" else [g.split(",") for g in plain[0].split("/")]
            )
        elif do == "oneway":
            if not plain or ">" not in plain[0]:
                raise ScenarioError(f"step {text!r}: oneway needs SRC>DST")
            data["src"], data["dst"] = plain[0].split(">", 1)
        elif do == "event":
            if len(plain) < 3:
                raise ScenarioError(f"step {text!r}: event needs AGENT KIND X,Y [ID]")
            data.update(agent=plain[0], kind=plain[1], position=_point(plain[2]))
            if len(plain) > 3:
                data["id"] = plain[3]
        elif do == "command":
            if len(plain) < 4:
                raise ScenarioError(f"step {text!r}: command needs AGENT and 3+ vertices")
            data.update(agent=plain[0], polygon=[_point(p) for p in plain[1:]])
        elif plain:
            data["agent"] = plain[0]
        names = {
            "mode": "mode",
            "loss": "loss",
            "delay": "delay_ms",
            "jitter": "jitter_ms",
            "period": "period_s",
            "down": "down_s",
            "id": "id",
            "operator": "operator",
        }
        for key, value in options.items():
            if key not in names:
                raise ScenarioError(f"step {text!r}: unknown option {key!r}")
            data[names[key]] = value if key in ("id", "operator", "mode") else float(value)
        return Step.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(f"step {text!r}: {_first_error(err)}") from None
    except ValueError as err:
        if isinstance(err, ScenarioError):
            raise
        raise ScenarioError(f"step {text!r}: {err}") from None
