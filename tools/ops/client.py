"""The operator's connection to a swarm: settings, session, and the swarm's current view.

`swarmctl` borrows a robot's (or an operator's) TOML config for the swarm id, the Zenoh
settings and the workspace (needed to turn latitude/longitude into workspace units), and
options override it: `--swarm`, `--connect`. Environment: SWARMCTL_CONFIG, SWARMCTL_SWARM,
SWARMCTL_CONNECT (comma separated), SWARMCTL_OPERATOR. An operator config's `[security]`
`signing_cert` / `signing_key` (relative to the config's folder) make everything sent signed
(`tools.ops.messages.to_wire`); the operator name then defaults to the certificate's.
"""

from __future__ import annotations

import contextlib
import os
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import zenoh

from protocol import codec, keys
from protocol.models import AgentState, Event, OperatorCommand, Zone
from protocol.signed import unwrap
from swarmd.bus import close_session
from swarmd.config import WorkspaceConfig, ZenohConfig
from swarmd.security import CertificateError
from swarmd.signing import Signer
from swarmd.workspace import Workspace
from tools.errors import UserError

M = TypeVar("M", Event, OperatorCommand, Zone)


@dataclass(frozen=True)
class ClientSettings:
    swarm: str
    operator: str
    zenoh: ZenohConfig
    workspace: Workspace
    frame: Any  # swarmd.geodesy.GeoFrame when the workspace is given in WGS84
    signer: Signer | None = None
    """The operator's signing identity; None sends unsigned messages."""


def client_settings(
    config: Path | None, swarm: str | None, connect: list[str] | None, operator: str | None
) -> ClientSettings:
    config = config or (
        Path(os.environ["SWARMCTL_CONFIG"]) if "SWARMCTL_CONFIG" in os.environ else None
    )
    data: dict[str, Any] = {}
    if config is not None:
        try:
            data = tomllib.loads(config.read_text())
        except OSError as err:
            raise UserError(f"cannot read {config}: {err.strerror}") from None
        except tomllib.TOMLDecodeError as err:
            raise UserError(f"{config}: not valid TOML: {err}") from None
    swarm = swarm or os.environ.get("SWARMCTL_SWARM") or data.get("swarm")
    if not swarm:
        raise UserError("which swarm? give --swarm ID or --config FILE (or SWARMCTL_SWARM)")
    signer = _signer(data, config)
    operator = (
        operator
        or os.environ.get("SWARMCTL_OPERATOR")
        or data.get("operator")
        or (signer.name if signer is not None else "operator")
    )
    if signer is not None and signer.name != operator:
        raise UserError(f"the signing key is for {signer.name!r}, not operator {operator!r}")
    try:
        keys.validate_id("swarm", swarm)
        keys.validate_id("operator", operator)
    except ValueError as err:
        raise UserError(str(err)) from None
    zenoh_data = dict(data.get("zenoh", {}))
    if connect is None and "SWARMCTL_CONNECT" in os.environ:
        connect = [c for c in os.environ["SWARMCTL_CONNECT"].split(",") if c]
    if connect is not None:
        zenoh_data["connect"] = connect
        zenoh_data["multicast"] = zenoh_data.get("multicast", False)
    # The operator only dials out: it listens nowhere, so it opens no port on its machine.
    zenoh_data["listen"] = []
    try:
        zenoh_config = ZenohConfig.model_validate(zenoh_data)
        workspace, frame = WorkspaceConfig.model_validate(
            data.get("workspace", {"width_m": 1.0, "height_m": 1.0})
        ).build()
    except ValueError as err:
        raise UserError(f"{config or 'settings'}: {err}".splitlines()[0]) from None
    if not zenoh_config.connect and not zenoh_config.multicast and zenoh_config.config_file is None:
        raise UserError(
            "no way to reach the swarm: give --connect ENDPOINT or a --config "
            "whose [zenoh] has connect or multicast"
        )
    return ClientSettings(swarm, operator, zenoh_config, workspace, frame, signer)


def _signer(data: dict[str, Any], config: Path | None) -> Signer | None:
    from tools.ops.messages import signer_from_table

    try:
        return signer_from_table(data, config.parent if config is not None else None)
    except (ValueError, CertificateError) as err:  # CertificateError is a ValueError
        raise UserError(f"{config or 'settings'}: {err}".splitlines()[0]) from None


@contextlib.contextmanager
def swarm_session(settings: ClientSettings) -> Iterator[zenoh.Session]:
    from swarmd.bus import open_session

    try:
        session = open_session(settings.zenoh)
    except zenoh.ZError as err:
        raise UserError(f"cannot open a Zenoh session: {err}".splitlines()[0]) from None
    except (OSError, ValueError) as err:
        # A [zenoh.tls] file that is missing or unreadable (the config names the paths).
        raise UserError(f"cannot open a Zenoh session: {err}".splitlines()[0]) from None
    try:
        yield session
    finally:
        close_session(session)


def live_agents(session: zenoh.Session, swarm: str, timeout: float = 2.0) -> list[str]:
    """The agents whose liveliness tokens are visible; waits up to `timeout` for the first."""
    deadline = time.monotonic() + timeout
    while True:
        replies = session.liveliness().get(keys.all_alive(swarm), timeout=1.0)
        names = sorted({keys.parse_key(str(r.ok.key_expr)).name for r in replies if r.ok})
        if names or time.monotonic() >= deadline:
            return names
        time.sleep(0.2)


def require_swarm(session: zenoh.Session, settings: ClientSettings) -> list[str]:
    agents = live_agents(session, settings.swarm)
    if not agents:
        where = ", ".join(settings.zenoh.connect) or "multicast"
        raise UserError(f"no swarm {settings.swarm!r} reachable via {where}")
    return agents


def _winners(
    session: zenoh.Session, selector: str, model: type[M], name: Callable[[M], str], timeout: float
) -> dict[str, M]:
    """Ask every live agent; keep, per name, the message that supersedes the others."""
    best: dict[str, M] = {}
    replies = session.get(selector, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            message = codec.decode(unwrap(reply.ok.payload.to_bytes()), model)
        except codec.DecodeError:
            continue
        current = best.get(name(message))
        if current is None or message.supersedes(current):
            best[name(message)] = message
    return best


def fetch_events(session: zenoh.Session, swarm: str, timeout: float = 2.0) -> dict[str, Event]:
    """Every event the live agents know, the winning revision of each."""
    return _winners(session, keys.events_query(swarm), Event, lambda e: e.id, timeout)


def fetch_commands(
    session: zenoh.Session, swarm: str, timeout: float = 2.0
) -> dict[str, OperatorCommand]:
    """Each operator's latest command, as the live agents hold them."""
    return _winners(
        session, keys.commands_query(swarm), OperatorCommand, lambda c: c.operator, timeout
    )


def fetch_zones(session: zenoh.Session, swarm: str, timeout: float = 2.0) -> dict[str, Zone]:
    """Every no-go zone the live agents know, the winning revision of each."""
    return _winners(session, keys.zones_query(swarm), Zone, lambda z: z.id, timeout)


def collect_states(session: zenoh.Session, swarm: str, seconds: float) -> dict[str, AgentState]:
    """The newest state of each agent heard within `seconds`."""
    subscriber = session.declare_subscriber(keys.all_state(swarm), zenoh.handlers.RingChannel(4096))
    states: dict[str, AgentState] = {}
    try:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.02)
                continue
            with contextlib.suppress(codec.DecodeError):
                state = codec.decode(unwrap(sample.payload.to_bytes()), AgentState)
                states[state.agent] = state
    finally:
        subscriber.undeclare()
    return states


def publish(session: zenoh.Session, key: str, payload: bytes) -> None:
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
