"""Admission: from raw bytes and their key to a message the core may apply, or a rejection.

Pure functions, no state: the core calls `admit` for every `Received` input and applies
only what comes back admitted. The rules, in order, each with its rejection code:

==========  ====================================================  =======================
arrives     rule                                                  rejected as
==========  ====================================================  =======================
any key     parses as one of this swarm's keys                    ``<via>:key``
put         kind is ck, state, event, cmd or zone                 ``put:key``
reply       kind is event, cmd or zone (we only query those)      ``reply:key``
query       one of ours: events, commands, zones, our ctl key     ``query:key``
ck, state   not on our own agent's key (never echoed to us)       ``own_agent_key``
relay       ``<key> NUL <bytes>`` of an event or command, which is    ``relay:<why>``
            then admitted as if it had come on its own key
payload     decodes strictly, within the workspace's bounds       ``<kind>:<code>``
event, cmd, signed by its originator under the swarm CA, in a     ``<kind>:<sig code>``
zone, ctl   role that may originate it (`swarmd.signing`; zones: operators only)
ck, state   the message's agent is the key's agent                ``<kind>:agent_mismatch``
event       the event's id is the key's id                        ``event:id_mismatch``
cmd         the command's operator is the key's operator          ``cmd:operator_mismatch``
zone        the zone's id is the key's id                         ``zone:id_mismatch``
ctl         a ControlRequest addressed to this agent              ``ctl:<code>``
==========  ====================================================  =======================

The core then judges an admitted message's time against its own wall clock (`untimely`:
``<kind>:time_past`` / ``<kind>:time_future``) and its origin's rate (`swarmd.rate_limits`:
``<kind>:rate_limited``). What an admitted message then does to the books (stale
revisions, replayed sequence numbers) is the core's to decide; those rejections come from
there.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol import codec, keys, limits
from protocol.models import (
    AgentState,
    CkUpdate,
    ControlRequest,
    Event,
    Message,
    OperatorCommand,
    Zone,
)
from swarmd.effects import Rejected
from swarmd.inputs import Received
from swarmd.signing import SignatureError, Verifier, open_message


@dataclass(frozen=True)
class AdmissionContext:
    """What admission needs to know about the receiver."""

    swarm: str
    agent: str
    bounds: tuple[float, float]
    """Workspace lengths (L1, L2) in workspace units."""
    verifier: Verifier | None = None
    """Checks the signature and role of every event, command and control request; None:
    the swarm runs unsigned (signed messages are still taken, unchecked)."""


@dataclass(frozen=True)
class CkIn:
    message: CkUpdate


@dataclass(frozen=True)
class StateIn:
    message: AgentState


@dataclass(frozen=True)
class EventIn:
    message: Event
    key: str
    """The key and bytes it came as, for relaying it unchanged (signature included)."""
    payload: bytes
    relay: bool = False
    """Relay it once learned: it came from this robot itself or from a fetch, so the peers
    may not have it; a put from its originator reached whoever the originator reaches."""


@dataclass(frozen=True)
class CommandIn:
    message: OperatorCommand
    key: str
    payload: bytes
    relay: bool = False


@dataclass(frozen=True)
class ZoneIn:
    message: Zone
    key: str
    payload: bytes
    relay: bool = False


@dataclass(frozen=True)
class ControlIn:
    request: ControlRequest


@dataclass(frozen=True)
class BooksQuery:
    """A peer asks for every event (``events``), every operator's command (``commands``) or
    every zone (``zones``)."""

    what: str


Admitted = CkIn | StateIn | EventIn | CommandIn | ZoneIn | ControlIn | BooksQuery

_AGENT_MESSAGES = (CkUpdate, AgentState)
"""What `CkUpdate | AgentState` matches, made once (not a union per message)."""
_PUT_KINDS = frozenset({"ck", "state", "event", "cmd", "zone", "relay"})
_REPLY_KINDS = frozenset({"event", "cmd", "zone"})


def admit(item: Received, context: AdmissionContext, wall_time: float) -> Admitted | Rejected:
    """Check one received input against the table above; never raises for any bytes.

    `wall_time` (Unix seconds) is when it arrived, for the signer's certificate validity.
    """
    if item.via == "query":
        return _admit_query(item, context, wall_time)
    try:
        parsed = keys.parse_key(item.key, context.swarm)
    except ValueError as err:
        return Rejected(f"{_kind_hint(item.key, item.via)}:key", str(err))
    allowed = _PUT_KINDS if item.via in ("put", "local") else _REPLY_KINDS
    if parsed.kind not in allowed:
        return Rejected(f"{item.via}:key", f"{item.key}: no {parsed.kind} arrives as a {item.via}")
    if parsed.kind == "relay":
        return _admit_relay(item, parsed.name, context, wall_time)
    if parsed.kind in ("ck", "state") and parsed.name == context.agent:
        # Our own publications never reach us (remote-only subscriptions), so a message on
        # our agent's keys is someone else's: an impostor, or a second robot with our id.
        return Rejected("own_agent_key", f"{item.key}: another node publishes under our id")
    kind = parsed.kind
    message = _decode(item, kind, context, wall_time)
    if isinstance(message, Rejected):
        return message
    if isinstance(message, _AGENT_MESSAGES):
        if message.agent != parsed.name:
            return Rejected(f"{kind}:agent_mismatch", f"{item.key} carries agent {message.agent!r}")
        return CkIn(message) if isinstance(message, CkUpdate) else StateIn(message)
    if isinstance(message, Event):
        if message.id != parsed.name:
            return Rejected("event:id_mismatch", f"{item.key} carries event {message.id!r}")
        return EventIn(message, item.key, item.payload, item.via in ("local", "reply"))
    if isinstance(message, OperatorCommand):
        if message.operator != parsed.name:
            return Rejected(
                "cmd:operator_mismatch", f"{item.key} carries operator {message.operator!r}"
            )
        return CommandIn(message, item.key, item.payload, item.via in ("local", "reply"))
    if isinstance(message, Zone):
        if message.id != parsed.name:
            return Rejected("zone:id_mismatch", f"{item.key} carries zone {message.id!r}")
        return ZoneIn(message, item.key, item.payload, item.via in ("local", "reply"))
    return Rejected(f"{kind}:type", f"{item.key}: unexpected {type(message).__name__}")


def _kind_hint(key: str, via: str) -> str:
    """What a key that does not parse looks like it was meant for (for the reason code):
    ``swarm/s/agent/-bad/ck`` is a broken c_k key; anything shapeless is named by `via`."""
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) >= 4 and parts[0] == "swarm":
        if parts[2] == "agent" and parts[-1] in ("ck", "state", "relay"):
            return parts[-1]
        if parts[2] in ("event", "cmd", "zone", "alive", "ctl"):
            return parts[2]
    return via


def relay_payload(key: str, payload: bytes) -> bytes:
    """What an agent puts on its relay key to re-announce `payload` received on `key`."""
    return key.encode() + b"\0" + payload


def _admit_relay(
    item: Received, relayer: str, context: AdmissionContext, wall_time: float
) -> Admitted | Rejected:
    """A peer re-announces an event or command: admit the inner message exactly as if it had
    come on its own key (the relayer only carries it; who originated it is the message's)."""
    if relayer == context.agent:
        return Rejected("own_agent_key", f"{item.key}: another node relays under our id")
    inner_key, sep, inner = item.payload.partition(b"\0")
    if not sep or len(inner_key) > 256:
        return Rejected("relay:framing", f"{item.key}: not <key> NUL <message>")
    try:
        key = inner_key.decode("ascii")
    except UnicodeDecodeError:
        return Rejected("relay:framing", f"{item.key}: the inner key is not ASCII")
    try:
        kind = keys.parse_key(key, context.swarm).kind
    except ValueError as err:
        return Rejected("relay:key", str(err))
    if kind not in _REPLY_KINDS:
        return Rejected("relay:key", f"{item.key}: only events, commands and zones are relayed")
    # As its originator's put: whoever relays it, it is not relayed again (digests carry it).
    return admit(Received(key, inner, item.now, "put"), context, wall_time)


def admit_link(key: str, context: AdmissionContext) -> str | Rejected | None:
    """The agent a liveliness key names; None for our own token (the subscriber sees it
    too); a rejection for anything that is not a liveliness key of this swarm."""
    try:
        parsed = keys.parse_key(key, context.swarm)
    except ValueError as err:
        return Rejected("alive:key", str(err))
    if parsed.kind != "alive":
        return Rejected("alive:key", f"{key}: not a liveliness key")
    if parsed.name == context.agent:
        return None
    return parsed.name


_KIND_TYPES: dict[str, type[Message]] = {
    "ck": CkUpdate,
    "state": AgentState,
    "event": Event,
    "cmd": OperatorCommand,
    "zone": Zone,
}


def _decode(
    item: Received, kind: str, context: AdmissionContext, wall_time: float
) -> Message | Rejected:
    expected = _KIND_TYPES[kind]
    try:
        if expected in _SIGNED:
            # Who sent it is proven by its signature, whoever relayed it: events from a
            # robot or an operator, commands only from an operator.
            opened = open_message(item.payload, wall_time, context.verifier, expected)
            message = opened.message
            codec.check_positions(message, context.bounds)
            return message
        return codec.decode(item.payload, expected, bounds=context.bounds)
    except SignatureError as err:
        return Rejected(f"{kind}:{err.code}", f"{item.key}: {err}")
    except codec.DecodeError as err:
        return Rejected(f"{kind}:{codec.reason_code(err)}", f"{item.key}: {err}")


_SIGNED = (Event, OperatorCommand, Zone)


def _admit_query(
    item: Received, context: AdmissionContext, wall_time: float
) -> Admitted | Rejected:
    if item.key == keys.events_query(context.swarm):
        return BooksQuery("events")
    if item.key == keys.commands_query(context.swarm):
        return BooksQuery("commands")
    if item.key == keys.zones_query(context.swarm):
        return BooksQuery("zones")
    if item.key != keys.control_key(context.swarm, context.agent):
        return Rejected("query:key", f"{item.key}: not one of our queryables")
    if not item.payload:
        return Rejected("ctl:empty", "control query without a request")
    try:
        # Only an operator may hold or resume a robot, proven by the request's signature.
        opened = open_message(item.payload, wall_time, context.verifier, ControlRequest)
    except SignatureError as err:
        return Rejected(f"ctl:{err.code}", str(err))
    except codec.DecodeError as err:
        return Rejected(f"ctl:{codec.reason_code(err)}", str(err))
    request = opened.message
    assert isinstance(request, ControlRequest)
    if request.agent != context.agent:
        return Rejected("ctl:agent_mismatch", f"this is {context.agent}, not {request.agent}")
    return ControlIn(request)


def admitted_kind(admitted: Admitted) -> str:
    """The reason-code prefix of an admitted message (``ck``, ``state``, ``event``, ...)."""
    return {
        CkIn: "ck",
        StateIn: "state",
        EventIn: "event",
        CommandIn: "cmd",
        ControlIn: "ctl",
        BooksQuery: "query",
    }[type(admitted)]


def untimely(admitted: Admitted, wall: float) -> Rejected | None:
    """A message stamped outside the window around the receiver's wall clock `wall`
    (`protocol.limits.check_time`): live ones (c_k, state, control) at most
    `MAX_LIVE_AGE_S` old, and nothing more than `MAX_FUTURE_SKEW_S` ahead; events,
    commands and zones may be old (a late joiner must learn them). ``<kind>:time_past`` /
    ``<kind>:time_future``."""
    if isinstance(admitted, BooksQuery):
        return None
    max_age: float | None = limits.MAX_LIVE_AGE_S
    if isinstance(admitted, ControlIn):
        stamp = admitted.request.time
    else:
        stamp = admitted.message.time
        if isinstance(admitted, EventIn | CommandIn | ZoneIn):
            max_age = None
    reason = limits.check_time(stamp, wall, max_age=max_age)
    if reason is None:
        return None
    kind = admitted_kind(admitted)
    return Rejected(f"{kind}:{reason}", f"stamped {stamp:.3f}, our clock {wall:.3f}")


def held_key(
    key: str, payload: bytes, swarm: str, agent: str
) -> tuple[tuple[str, str], bytes] | None:
    """For an event or command on its own key or in a peer's relay: the ("event", id) or
    ("cmd", operator) it is for and its bytes, to compare with what the receiver holds
    (equal bytes are a duplicate, found without decoding). None for anything else,
    including relays under our own id (admission rejects those)."""
    if "/event/" not in key and "/cmd/" not in key and not key.endswith("/relay"):
        return None  # most of what arrives (states, c_k): none of the three shapes below
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != "swarm" or parts[1] != swarm:
        return None
    if len(parts) == 5 and parts[2] == "agent" and parts[4] == "relay":
        if parts[3] == agent:
            return None
        inner_key, sep, payload = payload.partition(b"\0")
        if not sep or inner_key.count(b"/") != 3:
            return None
        parts = inner_key.decode("ascii", "replace").split("/")
        if parts[0] != "swarm" or parts[1] != swarm:
            return None
    if len(parts) != 4 or parts[2] not in ("event", "cmd"):
        return None
    return (parts[2], parts[3]), payload


__all__ = [
    "AdmissionContext",
    "Admitted",
    "BooksQuery",
    "CkIn",
    "CommandIn",
    "ControlIn",
    "EventIn",
    "StateIn",
    "ZoneIn",
    "admit",
    "admit_link",
    "admitted_kind",
    "held_key",
    "untimely",
]
