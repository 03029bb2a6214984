"""`swarmd` configuration: one TOML file per robot, validated, with environment overrides.

Environment variables override fields: `SWARMD_<FIELD>` for a top-level field and
`SWARMD_<SECTION>__<FIELD>` for a nested one (e.g. `SWARMD_AGENT=rover2`,
`SWARMD_LOOP__RATE_HZ=5`, `SWARMD_DATA_DIR=$STATE_DIRECTORY`). Values are read as TOML values
where they parse (numbers, booleans, arrays, quoted strings), else as plain strings.
A bad config raises `ConfigError` with one line naming the field and the problem.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agents.dynamics import Dynamics, make_dynamics
from agents.roles import DEFAULT_ROLES, Role, roles_from_table
from swarmd import defaults, rate_limits
from swarmd.errors import DeploymentError
from swarmd.geodesy import GeoFrame, workspace_from_corners
from swarmd.startup_env import PROCESS_VARIABLES
from swarmd.vehicle.mavlink_config import MavlinkConfig
from swarmd.vehicle.model import VehicleModel
from swarmd.workspace import Workspace
from swarmd.zenoh_runtime import DEFAULT_RX_THREADS, MAX_RX_THREADS
from swarmd.zone_config import Polygon, ZoneConfig, no_go_polygons
from swarmd.zones import MAX_ACTIVE_ZONE_VERTICES, MAX_ACTIVE_ZONES

Identifier = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")]
ENV_PREFIX = "SWARMD_"
NOT_FIELDS = ("SWARMD_CONFIG", *PROCESS_VARIABLES)
"""`SWARMD_` variables that are not config fields: the config's path, and what
`swarmd.startup_env` reads before the config is loaded."""


class ConfigError(DeploymentError, ValueError):
    pass


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ControllerOptions(Section):
    """`agents.ergodic.ErgodicController`'s keyword arguments; one left out (None) takes the
    controller's default for the dynamics model. Each is bounded where it stops meaning
    anything physical: a horizon of 1e308 steps would be an allocation at start, not a plan."""

    horizon: int | None = Field(None, ge=1, le=64)
    """Steps of the receding horizon (one tick each)."""
    R: float | None = Field(None, ge=1e-6, le=1e6)
    """Control weight (scalar), in units of the normalized ergodic forcing."""
    barrier_weight: float | None = Field(None, ge=0, le=1e6)
    barrier_band: float | None = Field(None, ge=0, le=0.5)
    """Width of the wall barrier's band, workspace units (longer side = 1)."""
    blend: float | None = Field(None, gt=0, le=1)
    max_turn: float | None = Field(None, gt=0, le=180)
    """Largest heading change per tick, degrees."""
    peer_prediction: float | None = Field(None, ge=0, le=50)
    """The gain on the others' predicted contribution (the unicycle's default is 10)."""
    current_weight: float | None = Field(None, ge=0.5, le=10)
    plan_gain: float | None = Field(None, ge=0, le=10)

    def as_kwargs(self) -> dict[str, float]:
        """The options given, as the controller's keyword arguments."""
        return {name: float(value) for name, value in self.model_dump(exclude_none=True).items()}


class LoopConfig(Section):
    rate_hz: float = Field(defaults.RATE_HZ, gt=0, le=200)
    ck_publish_hz: float = Field(defaults.CK_PUBLISH_HZ, gt=0, le=200)
    state_publish_hz: float = Field(defaults.RATE_HZ, gt=0, le=200)
    peer_timeout_s: float = Field(defaults.PEER_TIMEOUT_S, gt=0)
    sync_period_s: float = Field(10.0, gt=0)


class LimitsConfig(Section):
    """Per-origin rate limits on what peers push (`swarmd.rate_limits`): sustained per
    second and burst, for events per origin, commands and control requests per operator."""

    events_per_s: float = Field(rate_limits.EVENT_RATE_HZ, gt=0, le=1e4)
    event_burst: float = Field(rate_limits.EVENT_BURST, ge=1, le=1e6)
    commands_per_s: float = Field(rate_limits.COMMAND_RATE_HZ, gt=0, le=1e4)
    command_burst: float = Field(rate_limits.COMMAND_BURST, ge=1, le=1e6)
    control_per_s: float = Field(rate_limits.CONTROL_RATE_HZ, gt=0, le=1e4)
    control_burst: float = Field(rate_limits.CONTROL_BURST, ge=1, le=1e6)


class DynamicsConfig(Section):
    model: Literal["single_integrator", "double_integrator", "unicycle"] = "unicycle"
    max_speed_mps: float = Field(1.0, gt=0)
    max_turn_rate: float = Field(1.5, gt=0, description="rad/s, unicycle")
    min_speed_mps: float = Field(0.0, description="< 0 lets a unicycle reverse")
    max_accel_mps2: float = Field(1.0, gt=0, description="double integrator")

    def build(self, workspace: Workspace) -> Dynamics:
        speed = workspace.speed_to_units(self.max_speed_mps)
        if self.model == "unicycle":
            return make_dynamics(
                "unicycle",
                speed=speed,
                turn_rate=self.max_turn_rate,
                min_speed=workspace.speed_to_units(self.min_speed_mps),
            )
        if self.model == "double_integrator":
            return make_dynamics(
                "double_integrator",
                speed=speed,
                accel=workspace.speed_to_units(self.max_accel_mps2),
            )
        return make_dynamics("single_integrator", speed=speed)


class WorkspaceConfig(Section):
    """Either a local rectangle in metres, or a WGS84 box (south-west and north-east corners)."""

    width_m: float | None = Field(None, gt=0)
    height_m: float | None = Field(None, gt=0)
    sw_lat: float | None = Field(None, ge=-90, le=90)
    sw_lon: float | None = Field(None, ge=-180, le=180)
    ne_lat: float | None = Field(None, ge=-90, le=90)
    ne_lon: float | None = Field(None, ge=-180, le=180)
    # Where a local rectangle's south-west corner lies on the globe, when known: a MAVLink
    # vehicle reports WGS84 and needs it.
    origin_lat: float | None = Field(None, ge=-90, le=90)
    origin_lon: float | None = Field(None, ge=-180, le=180)

    @model_validator(mode="after")
    def _one_form(self) -> WorkspaceConfig:
        if (self.origin_lat is None) != (self.origin_lon is None):
            raise ValueError("give both origin_lat and origin_lon, or neither")
        if self.origin_lat is not None and self.sw_lat is not None:
            raise ValueError("origin_lat/origin_lon go with width_m/height_m, not with corners")
        local = self.width_m is not None or self.height_m is not None
        corners = [self.sw_lat, self.sw_lon, self.ne_lat, self.ne_lon]
        geo = any(v is not None for v in corners)
        if local and geo:
            raise ValueError("give either width_m/height_m or the sw_/ne_ corners, not both")
        if geo and any(v is None for v in corners):
            raise ValueError("a WGS84 workspace needs sw_lat, sw_lon, ne_lat and ne_lon")
        if local and (self.width_m is None or self.height_m is None):
            raise ValueError("a local workspace needs both width_m and height_m")
        if geo:
            assert self.sw_lat is not None and self.ne_lat is not None
            assert self.sw_lon is not None and self.ne_lon is not None
            if not (self.sw_lat < self.ne_lat and self.sw_lon < self.ne_lon):
                raise ValueError("the south-west corner must lie south and west of the north-east")
        return self

    @property
    def is_geographic(self) -> bool:
        return self.sw_lat is not None

    def build(self) -> tuple[Workspace, GeoFrame | None]:
        """(Workspace, GeoFrame or None)."""
        if self.is_geographic:
            assert self.sw_lat is not None and self.sw_lon is not None
            assert self.ne_lat is not None and self.ne_lon is not None
            geo_frame, workspace = workspace_from_corners(
                self.sw_lat, self.sw_lon, self.ne_lat, self.ne_lon
            )
            return workspace, geo_frame
        local = Workspace(self.width_m or 20.0, self.height_m or 20.0)
        if self.origin_lat is not None and self.origin_lon is not None:
            return local, GeoFrame(self.origin_lat, self.origin_lon)
        return local, None


class TlsConfig(Section):
    ca: Path
    cert: Path
    key: Path


class AclConfig(Section):
    """Who may do what: Zenoh access control generated from the swarm's identities (CNs)."""

    robots: tuple[Identifier, ...] = ()
    operators: tuple[Identifier, ...] = ()
    routers: tuple[Identifier, ...] = ()


class ZenohConfig(Section):
    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast: bool = False
    multicast_interface: str = "auto"
    multicast_address: str = "224.0.0.224:7446"
    gossip: bool = True
    lease_ms: int = Field(1000, ge=100, le=60000)
    """How long a silent peer stays linked. 1 s: a split was seen by every daemon in
    0.97-1.05 s (`swarmctl partition run split-heal --repeat 10`); one lease everywhere,
    because asymmetric leases broke recovery after a heal."""
    # Zenoh's unicast transport, QoS off either way (the daemon sets no priorities). Both
    # stalled the links that stay up for ~10 s in a split until `rx_threads` (below) fixed
    # it (9.6 s silences with Zenoh's own runtime, 0.2 s with 16 workers; `swarmctl
    # partition probe`). "lowlatency" was kept for a split seen in 1.0 s where "universal"
    # had taken 11-12 s; with the workers "universal" sees it in 0.53-0.86 s (`swarmctl
    # partition run notes/h-zen/split-heal-universal.toml --repeat 3`) and cost 0-16 % less
    # CPU per daemon, but the split-heal test failed with it once at load 97 (every loop
    # stalled 13-22 s; a BLOCK reply queued behind a lost peer's link is the suspect, as
    # the loop replies to queries itself): "lowlatency" stays until that is shown safe
    # (notes/h-zen.md).
    transport: Literal["universal", "lowlatency"] = "lowlatency"
    keep_alive: int = Field(4, ge=1, le=16)
    """Keep-alives per lease (Zenoh's default): a lost peer is noticed within one lease.
    The "lowlatency" transport sends them on every link at this rate each way, data or not
    (zenoh-transport's `keepalive_task`), about half of Zenoh's own threads' CPU at 16
    daemons; "universal" sends them only on a link with nothing else to send. 2 would save
    0.27 % of a core per daemon with "lowlatency" (notes/h-mem-round4.md), but it leaves a
    busy sender only half a lease before its peers drop a link that is up, and the
    split-heal test failed once at load 60 with it: kept at 4 until that is shown safe."""
    rx_threads: int = Field(DEFAULT_RX_THREADS, ge=2, le=MAX_RX_THREADS)
    """Zenoh receive workers: more than the peers this robot can lose at once, or a split
    stalls the links that stay up for 10 s (`swarmd.zenoh_runtime`)."""
    config_file: Path | None = None
    tls: TlsConfig | None = None
    acl: AclConfig | None = None

    @model_validator(mode="after")
    def _acl_needs_tls(self) -> ZenohConfig:
        if self.acl is not None and self.tls is None:
            raise ValueError("[zenoh.acl] needs [zenoh.tls]: identities come from certificates")
        return self


class SecurityConfig(Section):
    """End-to-end message signatures (`swarmd.signing`).

    `require_signatures` None means: required when `[zenoh.tls]` is configured, off without
    it (the local simulation). When required, every event, command and control request
    must be signed by its originator under the swarm CA (`ca`, default `[zenoh.tls].ca`).
    `signing_cert` / `signing_key` are this node's Ed25519 signing pair (`swarmctl keys`
    writes them as robots/NAME.sign.crt and .sign.key) for what it originates.
    """

    require_signatures: bool | None = None
    ca: Path | None = None
    signing_cert: Path | None = None
    signing_key: Path | None = None

    @model_validator(mode="after")
    def _pair(self) -> SecurityConfig:
        if (self.signing_cert is None) != (self.signing_key is None):
            raise ValueError("[security] needs both signing_cert and signing_key, or neither")
        return self


class SimVehicleConfig(Section):
    start_m: tuple[float, float] | None = None
    heading: float = 0.0
    # Wall time (s since the epoch) before which the sim vehicle stays put with no fix:
    # `swarmctl sim --daemons` starts its fleet together with it.
    hold_until_wall: float | None = None


class VehicleConfig(Section):
    backend: Literal["sim", "mavlink"] = "sim"
    sim: SimVehicleConfig = SimVehicleConfig()
    mavlink: MavlinkConfig | None = None
    # What the vehicle can do (turn rate, acceleration, braking; ArduRover's parameters).
    model: VehicleModel = VehicleModel()

    @model_validator(mode="after")
    def _mavlink_needs_section(self) -> VehicleConfig:
        if self.backend == "mavlink" and self.mavlink is None:
            raise ValueError("backend 'mavlink' needs a [vehicle.mavlink] section")
        return self


class RecordConfig(Section):
    enabled: bool = True
    max_bytes: int = Field(64 * 1024 * 1024, ge=1024 * 1024)
    keep: int = Field(8, ge=1)
    # A Foxglove websocket on this port streams the recorder's channels live (needs the
    # `live` extra: foxglove-sdk).
    foxglove_port: int | None = Field(None, ge=1, le=65535)


class PlannerConfig(Section):
    """`[planner]`: the local planner between the controller and the vehicle (metres)."""

    # Upper bounds are physical: a ground robot's body, its neighbours' distance and the
    # slack around them are metres, not kilometres (a typo in units is refused here rather
    # than leaving the planner no lawful move); the body must also fit the field (below).
    enabled: bool = True
    min_separation_m: float = Field(1.0, ge=0.0, le=50.0)
    robot_radius_m: float = Field(0.3, ge=0.0, le=10.0)
    margin_m: float = Field(0.1, ge=0.0, le=10.0)
    yield_margin_m: float = Field(0.3, ge=0.0, le=10.0)
    horizon_s: float = Field(2.0, gt=0.0, le=10.0)
    dd_keep_out_sigmas: float = Field(1.5, ge=0.0, le=5.0)
    """Keep out of this many standard deviations around an active DD (0: off)."""


class DaemonConfig(Section):
    swarm: Identifier
    agent: Identifier
    role: Identifier = "explorer"
    data_dir: Path = Path("./swarmd-data")
    controller: Literal["ergodic", "smc"] = "ergodic"
    k: int = Field(defaults.K, ge=1, le=32)
    memory_s: float | None = Field(defaults.MEMORY_S, gt=0)
    controller_options: ControllerOptions = ControllerOptions()
    roles: dict[str, dict[str, Any]] = Field(default_factory=dict)
    loop: LoopConfig = LoopConfig()
    limits: LimitsConfig = LimitsConfig()
    dynamics: DynamicsConfig = DynamicsConfig()
    workspace: WorkspaceConfig = WorkspaceConfig(width_m=20.0, height_m=20.0)
    zenoh: ZenohConfig = ZenohConfig()
    vehicle: VehicleConfig = VehicleConfig()
    record: RecordConfig = RecordConfig()
    security: SecurityConfig = SecurityConfig()
    zones: list[ZoneConfig] = Field(default_factory=list, max_length=MAX_ACTIVE_ZONES)
    """No-go zones (`swarmd.zone_config`): the target is zero inside, robots keep out."""
    planner: PlannerConfig = PlannerConfig()

    @model_validator(mode="after")
    def _role_known(self) -> DaemonConfig:
        table = self.role_table()
        if self.role not in table:
            raise ValueError(f"role {self.role!r} is not in the role table {sorted(table)}")
        return self

    @model_validator(mode="after")
    def _planner_body_fits(self) -> DaemonConfig:
        if not self.planner.enabled:
            return self
        workspace, _ = self.workspace.build()
        body = self.planner.robot_radius_m + self.planner.margin_m
        if 2.0 * body >= min(workspace.width, workspace.height):
            raise ValueError(
                f"[planner] robot_radius_m + margin_m = {body:g} m leaves no room in the "
                f"{workspace.width:g} m x {workspace.height:g} m workspace"
            )
        return self

    @model_validator(mode="after")
    def _signatures_need_a_ca(self) -> DaemonConfig:
        if self.signatures_required and self.signature_ca is None:
            raise ValueError(
                "[security] require_signatures = true needs the swarm CA: set "
                "[security] ca or [zenoh.tls]"
            )
        return self

    @property
    def signatures_required(self) -> bool:
        """Whether received messages must be signed (see `SecurityConfig`)."""
        if self.security.require_signatures is None:
            return self.zenoh.tls is not None
        return self.security.require_signatures

    @property
    def signature_ca(self) -> Path | None:
        """The CA certificate signatures are checked against."""
        if self.security.ca is not None:
            return self.security.ca
        return self.zenoh.tls.ca if self.zenoh.tls is not None else None

    def no_go_zones(self) -> tuple[Polygon, ...]:
        """The `[[zones]]` as polygons in workspace units (`CoreSettings.no_go_zones`).

        Raises:
            ValueError: if a zone cannot be read or lies outside the workspace.
        """
        workspace, frame = self.workspace.build()
        return no_go_polygons(self.zones, workspace, frame)

    def role_table(self) -> dict[str, Role]:
        table = dict(DEFAULT_ROLES)
        table.update(roles_from_table(self.roles))
        return table


def _env_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_env(data: dict[str, Any], environ: Mapping[str, str]) -> dict[str, Any]:
    """Overlay `SWARMD_A__B=value` variables onto the parsed TOML tree (returns a copy)."""
    out: dict[str, Any] = _deep_copy(data)
    for name in sorted(environ):
        if not name.startswith(ENV_PREFIX) or name in NOT_FIELDS:
            continue
        path = [p.lower() for p in name[len(ENV_PREFIX) :].split("__") if p]
        if not path:
            continue
        node = out
        for part in path[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = node[part] = {}
            node = child
        node[path[-1]] = _env_value(environ[name])
    return out


def env_fields(environ: Mapping[str, str]) -> dict[tuple[str, ...], str]:
    """Field path -> the `SWARMD_...` variable that sets it (what `apply_env` overlays)."""
    out: dict[tuple[str, ...], str] = {}
    for name in sorted(environ):
        if not name.startswith(ENV_PREFIX) or name in NOT_FIELDS:
            continue
        path = tuple(p.lower() for p in name[len(ENV_PREFIX) :].split("__") if p)
        if path:
            out[path] = name
    return out


def _deep_copy(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in data.items()}


def _first_error(err: ValidationError) -> str:
    first = err.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "config"
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown field"
    return f"{where}: {message}"


def parse_config(
    data: dict[str, Any], environ: Mapping[str, str] | None = None, source: str = "config"
) -> DaemonConfig:
    environ = os.environ if environ is None else environ
    merged = apply_env(data, environ)
    try:
        config = DaemonConfig.model_validate(merged)
    except ValidationError as err:
        # A value from the environment is named by its variable, not by the TOML file.
        loc = tuple(str(p) for p in err.errors()[0]["loc"])
        from_env = env_fields(environ)
        variable = next(
            (from_env[loc[:n]] for n in range(len(loc), 0, -1) if loc[:n] in from_env), None
        )
        if variable is not None:
            shown = environ[variable]
            raise ConfigError(
                f"{variable}={shown[:40]!r} (environment): {_first_error(err)}"
            ) from None
        raise ConfigError(f"{source}: {_first_error(err)}") from None
    try:
        workspace, frame = config.workspace.build()
        if config.vehicle.backend == "mavlink" and frame is None:
            raise ValueError(
                "workspace: a MAVLink vehicle needs the workspace on the globe: give the "
                "sw_/ne_ corners, or origin_lat/origin_lon of the local rectangle"
            )
        config.dynamics.build(workspace)
        vertices = sum(len(p) for p in no_go_polygons(config.zones, workspace, frame))
        if vertices > MAX_ACTIVE_ZONE_VERTICES:
            raise ValueError(
                f"zones: {vertices} vertices in all, at most {MAX_ACTIVE_ZONE_VERTICES}"
            )
        if config.loop.ck_publish_hz > config.loop.rate_hz:
            raise ValueError("loop.ck_publish_hz cannot exceed loop.rate_hz")
        if config.vehicle.sim.start_m is not None:
            start = config.vehicle.sim.start_m
            if not all(math.isfinite(v) for v in start) or not workspace.contains(
                workspace.to_units(start)
            ):
                raise ValueError(f"vehicle.sim.start_m {start} lies outside the workspace")
    except ValueError as err:
        overridden = ", ".join(sorted(env_fields(environ).values()))
        also = f" (with {overridden} from the environment)" if overridden else ""
        raise ConfigError(f"{source}{also}: {err}") from None
    return config


def load_config(path: Path, environ: Mapping[str, str] | None = None) -> DaemonConfig:
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read config {path}: {err.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    return parse_config(data, environ, source=str(path))
