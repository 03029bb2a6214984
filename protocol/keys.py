"""The Zenoh key space of a swarm, and the limits every peer agrees on.

Every key lives under ``swarm/<swarm>/`` so that two swarms sharing a Zenoh
network (two test benches, a simulation next to real vehicles) never see each
other's traffic: a subscriber only ever declares keys built from its own swarm id.

===========================================  ==========  ===========================================
Key                                          Zenoh use   Payload (``protocol.codec``, type tag)
===========================================  ==========  ===========================================
``swarm/<swarm>/agent/<agent>/ck``           put/sub     ``CkUpdate`` ("ck"): the agent's c_k
                                                         statistics
``swarm/<swarm>/agent/<agent>/state``        put/sub     ``AgentState`` ("state") at the full rate,
                                                         put only while an operator subscribes
``swarm/<swarm>/agent/<agent>/sync``         put/sub     ``AgentState`` ("state") at about 1 Hz and
                                                         at every change of books, for every peer
``swarm/<swarm>/agent/<agent>/near/<x>/<y>`` put/sub     ``AgentState`` ("state") at the full rate,
                                                         for the peers in the 3x3 cells around
                                                         cell (x, y) (``near_cell``)
``swarm/<swarm>/agent/<agent>/relay``        put/sub     an event or command the agent re-announces:
                                                         ``<key> NUL <its bytes>``, unchanged
``swarm/<swarm>/alive/<agent>``              liveliness  none; the token exists while the agent runs
``swarm/<swarm>/event/<event-id>``           put/sub     ``Event`` ("event"), every revision on the
                                                         event's own key
``swarm/<swarm>/cmd/<operator>``             put/sub     ``OperatorCommand`` ("cmd"), one live
                                                         command per operator
``swarm/<swarm>/zone/<zone-id>``             put/sub     ``Zone`` ("zone"), every revision on the
                                                         zone's own key
``swarm/<swarm>/event/*``                    queryable   a get is answered with every known event,
                                                         one reply each, on ``event/<event-id>``
``swarm/<swarm>/cmd/*``                      queryable   a get is answered with each operator's
                                                         latest command, one reply each, on
                                                         ``cmd/<operator>``
``swarm/<swarm>/zone/*``                     queryable   a get is answered with every known zone,
                                                         one reply each, on ``zone/<zone-id>``
``swarm/<swarm>/ctl/<agent>``                queryable   a get carrying a ``ControlRequest``
                                                         ("ctl") for that one agent, e.g. resume
                                                         after a human took over the vehicle
===========================================  ==========  ===========================================

The two queryables over the event and command spaces let a peer that joins late (or
restarts) catch up on state that was published before it subscribed; replies come on the
item's own key so the same handler can process a reply and a live sample.

Identifiers (swarm, agent, operator, event id, role) are one key chunk each and must
match ``^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$``. That rules out ``/`` (which would
shift every chunk after it) and Zenoh's wildcard and verbatim characters ``*``,
``$``, ``?``, ``#``, so a peer can never publish on, or subscribe to, someone
else's key by choosing its own name.
"""

from __future__ import annotations

import functools
import re
from typing import Literal, NamedTuple, get_args

SCHEMA_VERSION = 1
"""Wire schema version carried in every envelope; bump on incompatible changes."""

MAX_MESSAGE_BYTES = 65536
"""Largest encoded message a peer accepts (and produces)."""

MAX_K = 32
"""Largest number of Fourier coefficients per dimension in a c_k update."""

MAX_REGION_POINTS = 4096
"""Largest number of points (or polygon vertices) in one region."""

MAX_PEERS = 256
"""Largest number of peers an agent state may list."""

MAX_REGIONS = 64
"""Largest number of regions in one operator command."""

MAX_ZONE_VERTICES = 64
"""Largest number of vertices of one no-go zone: each becomes a fence point on every robot's
autopilot (ArduPilot keeps a few hundred fence points in all)."""

MAX_ID_LENGTH = 64

ID_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A whole valid identifier (`ID_RE.fullmatch`); `validate_id` says what is wrong with
any other."""
_ID_RE = ID_RE
_FIRST_CHAR_RE = re.compile(r"[A-Za-z0-9]")
_ID_CHAR_RE = re.compile(r"[A-Za-z0-9_.-]")

KeyKind = Literal["ck", "state", "relay", "alive", "event", "cmd", "ctl", "zone", "query"]
"""What a key is for; the message kinds equal the codec's type tags."""

KEY_KINDS: frozenset[str] = frozenset(get_args(KeyKind))

_QUERY_NAMES = ("events", "commands", "zones")
_ROOT = "swarm"
PARSED_KEYS_CACHED = 4096
"""Keys `parse_key` remembers (least recently used go first): several per peer."""


class ParsedKey(NamedTuple):
    """A received key split into its parts; ``name`` is the agent, operator, event or zone
    id, or the queryable's name ("events", "commands", "zones") for ``kind == "query"``."""

    swarm: str
    kind: KeyKind
    name: str


def validate_id(kind: str, value: object) -> str:
    """Return ``value`` if it is a valid identifier, else raise ValueError saying what
    is wrong; ``kind`` (e.g. "agent") only names the identifier in the message."""
    if not isinstance(value, str):
        raise ValueError(f"{kind} id must be a string, got {type(value).__name__}")
    if _ID_RE.fullmatch(value) is not None:
        return value
    if not value:
        raise ValueError(f"{kind} id must not be empty")
    if len(value) > MAX_ID_LENGTH:
        raise ValueError(
            f"{kind} id is {len(value)} characters long, at most {MAX_ID_LENGTH} allowed"
        )
    if _FIRST_CHAR_RE.fullmatch(value[0]) is None:
        raise ValueError(f"{kind} id {value!r} must start with a letter or digit")
    bad = next(c for c in value if _ID_CHAR_RE.fullmatch(c) is None)
    raise ValueError(
        f"{kind} id {value!r} contains {bad!r}; only letters, digits, '_', '.', '-' allowed"
    )


def _base(swarm: str) -> str:
    return f"{_ROOT}/{validate_id('swarm', swarm)}"


def ck_key(swarm: str, agent: str) -> str:
    return f"{_base(swarm)}/agent/{validate_id('agent', agent)}/ck"


def state_key(swarm: str, agent: str) -> str:
    return f"{_base(swarm)}/agent/{validate_id('agent', agent)}/state"


def sync_key(swarm: str, agent: str) -> str:
    """The agent's state for every peer, at a low rate (digests, roles, positions)."""
    return f"{_base(swarm)}/agent/{validate_id('agent', agent)}/sync"


def all_sync(swarm: str) -> str:
    return f"{_base(swarm)}/agent/*/sync"


MAX_CELL = 9999
"""Largest neighbourhood cell index along an axis (workspace units / cell size)."""


def _cell(value: object) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= MAX_CELL:
        raise ValueError(f"cell index must be an integer in [0, {MAX_CELL}], got {value!r}")
    return value


def near_key(swarm: str, agent: str, cell: tuple[int, int]) -> str:
    """The agent's full-rate state for its neighbours: it is in cell `cell` (x, y)."""
    x, y = _cell(cell[0]), _cell(cell[1])
    return f"{_base(swarm)}/agent/{validate_id('agent', agent)}/near/{x}/{y}"


def all_near(swarm: str, cell: tuple[int, int]) -> str:
    """Every agent's full-rate state from cell `cell` (x, y)."""
    x, y = _cell(cell[0]), _cell(cell[1])
    return f"{_base(swarm)}/agent/*/near/{x}/{y}"


def relay_key(swarm: str, agent: str) -> str:
    """Where `agent` re-announces events and commands it learned, on a publisher declared
    at start: routes that exist before a partition keep flowing through it (zenoh 1.10 was
    measured to stall puts on new keys behind a black-holed peer)."""
    return f"{_base(swarm)}/agent/{validate_id('agent', agent)}/relay"


def all_relay(swarm: str) -> str:
    return f"{_base(swarm)}/agent/*/relay"


def alive_key(swarm: str, agent: str) -> str:
    return f"{_base(swarm)}/alive/{validate_id('agent', agent)}"


def event_key(swarm: str, event_id: str) -> str:
    return f"{_base(swarm)}/event/{validate_id('event', event_id)}"


def command_key(swarm: str, operator: str) -> str:
    return f"{_base(swarm)}/cmd/{validate_id('operator', operator)}"


def zone_key(swarm: str, zone_id: str) -> str:
    return f"{_base(swarm)}/zone/{validate_id('zone', zone_id)}"


def control_key(swarm: str, agent: str) -> str:
    return f"{_base(swarm)}/ctl/{validate_id('agent', agent)}"


def all_ck(swarm: str) -> str:
    return f"{_base(swarm)}/agent/*/ck"


def all_state(swarm: str) -> str:
    return f"{_base(swarm)}/agent/*/state"


def all_alive(swarm: str) -> str:
    return f"{_base(swarm)}/alive/*"


def all_events(swarm: str) -> str:
    return f"{_base(swarm)}/event/*"


def all_commands(swarm: str) -> str:
    return f"{_base(swarm)}/cmd/*"


def all_zones(swarm: str) -> str:
    return f"{_base(swarm)}/zone/*"


def zones_query(swarm: str) -> str:
    """The zone space, as `events_query` is the event space."""
    return all_zones(swarm)


def events_query(swarm: str) -> str:
    """The selector a late joiner gets, and the queryable every agent declares.

    It is the event space itself: Zenoh only lets a queryable reply on keys that intersect
    the query, and each reply comes on the event's own key.
    """
    return all_events(swarm)


def commands_query(swarm: str) -> str:
    return all_commands(swarm)


def parse_key(key: str, swarm: str | None = None) -> ParsedKey:
    """Split a concrete received key; raise ValueError if it is not one of ours.

    With ``swarm`` given, keys of any other swarm are rejected too, which is what a
    handler wants when its subscription could have matched more than intended.
    """
    if not isinstance(key, str):
        raise ValueError(f"key must be a string, got {type(key).__name__}")
    if type(key) is not str:  # a str subclass: not cached (its hash or == could be anything)
        return _parse_key(key, swarm)
    return _parse_key_cached(key, swarm)


@functools.lru_cache(maxsize=PARSED_KEYS_CACHED)
def _parse_key_cached(key: str, swarm: str | None) -> ParsedKey:
    """`_parse_key`, remembered: a daemon parses the same few keys (each peer's c_k, state,
    ...) many times a second. Only keys that parse are kept (a ValueError is not cached), so
    hostile keys cost what they did and the cache holds at most `PARSED_KEYS_CACHED`."""
    return _parse_key(key, swarm)


def _parse_key(key: str, swarm: str | None) -> ParsedKey:
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != _ROOT:
        raise ValueError(f"key {key!r} is not under '{_ROOT}/<swarm>/'")
    sid = validate_id("swarm", parts[1])
    if swarm is not None and sid != swarm:
        raise ValueError(f"key {key!r} belongs to swarm {sid!r}, not {swarm!r}")
    rest = parts[2:]
    if len(rest) == 3 and rest[0] == "agent" and rest[2] == "sync":
        return ParsedKey(sid, "state", validate_id("agent", rest[1]))
    if len(rest) == 5 and rest[0] == "agent" and rest[2] == "near":
        for index in rest[3:]:
            if not (index.isdigit() and index.isascii() and len(index) <= 4):
                raise ValueError(f"key {key!r} has a bad cell index {index!r}")
        return ParsedKey(sid, "state", validate_id("agent", rest[1]))
    if len(rest) == 3 and rest[0] == "agent" and rest[2] in ("ck", "state", "relay"):
        kind: KeyKind = "ck" if rest[2] == "ck" else ("state" if rest[2] == "state" else "relay")
        return ParsedKey(sid, kind, validate_id("agent", rest[1]))
    if len(rest) == 2:
        section, name = rest
        if section == "alive":
            return ParsedKey(sid, "alive", validate_id("agent", name))
        if section == "event":
            return ParsedKey(sid, "event", validate_id("event", name))
        if section == "cmd":
            return ParsedKey(sid, "cmd", validate_id("operator", name))
        if section == "zone":
            return ParsedKey(sid, "zone", validate_id("zone", name))
        if section == "ctl":
            return ParsedKey(sid, "ctl", validate_id("agent", name))
        if section == "query" and name in _QUERY_NAMES:
            return ParsedKey(sid, "query", name)
    raise ValueError(f"key {key!r} is not a known swarm key")
