from __future__ import annotations

from collections.abc import Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st
from protocol_strategies import ids

from protocol import keys
from protocol.keys import ParsedKey, parse_key, validate_id


def test_concrete_keys() -> None:
    assert keys.ck_key("s1", "r7") == "swarm/s1/agent/r7/ck"
    assert keys.state_key("s1", "r7") == "swarm/s1/agent/r7/state"
    assert keys.alive_key("s1", "r7") == "swarm/s1/alive/r7"
    assert keys.event_key("s1", "ev-3") == "swarm/s1/event/ev-3"
    assert keys.command_key("s1", "alice") == "swarm/s1/cmd/alice"
    assert keys.control_key("s1", "r7") == "swarm/s1/ctl/r7"
    assert keys.events_query("s1") == "swarm/s1/event/*"
    assert keys.commands_query("s1") == "swarm/s1/cmd/*"


def test_wildcards() -> None:
    assert keys.all_ck("s1") == "swarm/s1/agent/*/ck"
    assert keys.all_state("s1") == "swarm/s1/agent/*/state"
    assert keys.all_alive("s1") == "swarm/s1/alive/*"
    assert keys.all_events("s1") == "swarm/s1/event/*"
    assert keys.all_commands("s1") == "swarm/s1/cmd/*"


def test_constants() -> None:
    assert keys.SCHEMA_VERSION == 1
    assert keys.MAX_MESSAGE_BYTES == 65536
    assert keys.MAX_K == 32
    assert keys.MAX_REGION_POINTS == 4096


BUILDERS: list[tuple[Callable[[str, str], str], str]] = [
    (keys.ck_key, "ck"),
    (keys.state_key, "state"),
    (keys.alive_key, "alive"),
    (keys.event_key, "event"),
    (keys.command_key, "cmd"),
    (keys.control_key, "ctl"),
]


@pytest.mark.parametrize(("build", "kind"), BUILDERS)
@given(swarm=ids, name=ids)
def test_parse_inverts_builders(
    build: Callable[[str, str], str], kind: str, swarm: str, name: str
) -> None:
    assert parse_key(build(swarm, name)) == ParsedKey(swarm, kind, name)  # type: ignore[arg-type]


def test_parse_queries() -> None:
    assert parse_key("swarm/s/query/events") == ParsedKey("s", "query", "events")
    assert parse_key("swarm/s/query/commands") == ParsedKey("s", "query", "commands")


@pytest.mark.parametrize(
    "key",
    [
        "",
        "swarm",
        "swarm/s",
        "swarm/s/agent/r1",
        "swarm/s/agent/r1/ck/extra",
        "swarm/s/agent/r1/pose",
        "swarm/s/agent/*/ck",
        "swarm/s/alive/*",
        "swarm/s/alive/**",
        "swarm/*/alive/r1",
        "swarm/s/alive/$*",
        "swarm/s/alive/",
        "swarm/s/alive/r1/",
        "/swarm/s/alive/r1",
        "swarm//alive/r1",
        "swarms/s/alive/r1",
        "other/s/alive/r1",
        "swarm/s/query/agents",
        "swarm/s/query/events/x",
        "swarm/s/unknown/x",
        "swarm/s/event/a?b",
        "swarm/s/event/a#b",
        "swarm/s/event/-leading-dash",
        "swarm/s/event/" + "x" * 65,
    ],
)
def test_parse_rejects_foreign_keys(key: str) -> None:
    with pytest.raises(ValueError):
        parse_key(key)


def test_parse_checks_swarm() -> None:
    assert parse_key("swarm/a/alive/r1", swarm="a").swarm == "a"
    with pytest.raises(ValueError, match="swarm 'b'"):
        parse_key("swarm/b/alive/r1", swarm="a")


@given(ids)
def test_valid_ids_pass(value: str) -> None:
    assert validate_id("agent", value) == value


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("", "empty"),
        ("a/b", "'/'"),
        ("a*", "'*'"),
        ("a$b", "'$'"),
        ("a?", "'?'"),
        ("a#", "'#'"),
        ("a b", "' '"),
        ("x" * 65, "65 characters"),
        ("_a", "start with"),
        (".hidden", "start with"),
        ("abc\n", "'\\n'"),
        ("caf\u00e9", "'\u00e9'"),
        ("\u0661", "start with"),
        (5, "must be a string"),
        (None, "must be a string"),
    ],
)
def test_bad_ids_name_the_problem(value: object, fragment: str) -> None:
    with pytest.raises(ValueError, match=r"^operator id") as info:
        validate_id("operator", value)
    assert fragment in str(info.value)


def test_max_length_id_is_valid() -> None:
    assert validate_id("agent", "a" * 64) == "a" * 64


@pytest.mark.parametrize("bad", ["a/b", "*", "", "a$"])
def test_builders_reject_bad_ids(bad: str) -> None:
    with pytest.raises(ValueError):
        keys.ck_key(bad, "r1")
    with pytest.raises(ValueError):
        keys.ck_key("s", bad)
    with pytest.raises(ValueError):
        keys.all_events(bad)


@given(st.text(max_size=80))
def test_parse_never_raises_anything_but_value_error(key: str) -> None:
    try:
        parsed = parse_key(key)
    except ValueError:
        return
    assert key.startswith(f"swarm/{parsed.swarm}/")


def test_parse_key_is_remembered_only_for_keys_that_parse() -> None:
    good = keys.ck_key("s1", "r1")
    assert parse_key(good, "s1") is parse_key(good, "s1")
    assert parse_key(good, "s1") == ParsedKey("s1", "ck", "r1")
    assert parse_key(good) == ParsedKey("s1", "ck", "r1")
    for _ in range(2):  # a refusal is never remembered as an answer
        with pytest.raises(ValueError, match="not 's2'"):
            parse_key(good, "s2")
        with pytest.raises(ValueError, match="bad cell index"):
            parse_key("swarm/s1/agent/r1/near/1/x", "s1")

    class Sly(str):
        def __hash__(self) -> int:
            return hash(good)

        def __eq__(self, other: object) -> bool:
            return True

    # A str subclass that claims to equal anything is parsed for what it is, never looked
    # up among remembered keys.
    with pytest.raises(ValueError):
        parse_key(Sly("swarm/s1/nothing"), "s1")
