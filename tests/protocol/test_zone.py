"""The no-go zone record: its bounds, its supersedes rule, its key and its wire form."""

from __future__ import annotations

from typing import Any

import msgpack
import pytest
from pydantic import ValidationError

from protocol import MAX_ZONE_VERTICES, DecodeError, Zone, decode, encode, keys

SQUARE = ((0.2, 0.2), (0.4, 0.2), (0.4, 0.4), (0.2, 0.4))


def zone(**overrides: Any) -> Zone:
    fields: dict[str, Any] = {
        "id": "pond",
        "polygon": SQUARE,
        "status": "active",
        "operator": "alice",
        "time": 10.0,
        "revision": 0,
    }
    fields.update(overrides)
    return Zone(**fields)


def test_a_zone_round_trips_with_its_polygon_packed_as_one_bin() -> None:
    z = zone()
    data = encode(z)
    body = msgpack.unpackb(data)["b"]
    assert isinstance(body["polygon"], bytes) and len(body["polygon"]) == 16 * len(SQUARE)
    assert decode(data, Zone) == z


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"polygon": SQUARE[:2]}, "polygon"),
        ({"polygon": ((0.1, 0.1), (0.2, 0.2), (0.3, 0.3))}, "polygon"),  # no area
        ({"polygon": ((0.1, 0.1), (1.5, 0.1), (0.3, 0.3))}, "polygon.1.0"),
        ({"polygon": ((0.1, float("nan")), (0.5, 0.1), (0.3, 0.3))}, "polygon.0.1"),
        ({"polygon": SQUARE * (MAX_ZONE_VERTICES // 4 + 1)}, "polygon"),
        ({"polygon": ((0.1, 0.1), (0.3, 0.3), (0.3, 0.1), (0.1, 0.3))}, "polygon"),  # a bow tie
        ({"polygon": ((0.1, 0.1), (0.5, 0.1), (0.3, 0.1), (0.3, 0.4))}, "polygon"),  # doubles back
        ({"status": "deleted"}, "status"),
        ({"id": "a/b"}, "id"),
        ({"operator": "*"}, "operator"),
        ({"revision": -1}, "revision"),
        ({"time": 1e11}, "time"),
    ],
)
def test_out_of_bounds_fields_are_named(overrides: dict[str, Any], field: str) -> None:
    with pytest.raises(ValidationError) as info:
        zone(**overrides)
    assert ".".join(str(p) for p in info.value.errors()[0]["loc"]) == field


def test_a_polygon_that_is_not_float64_pairs_is_a_decode_error() -> None:
    env = msgpack.unpackb(encode(zone()))
    env["b"]["polygon"] = env["b"]["polygon"][:-8]
    with pytest.raises(DecodeError) as info:
        decode(msgpack.packb(env, use_bin_type=True), Zone)
    assert info.value.field == "polygon"
    env["b"]["polygon"] = [[0.1, 0.1]] * 3
    with pytest.raises(DecodeError):
        decode(msgpack.packb(env, use_bin_type=True), Zone)


def test_decode_with_bounds_checks_every_vertex() -> None:
    z = zone(polygon=((0.2, 0.2), (1.0, 0.2), (0.9, 1.0)))
    with pytest.raises(DecodeError) as info:
        decode(encode(z), Zone, bounds=(1.0, 0.5))
    assert info.value.code == "bounds" and info.value.field == "polygon.2"


def test_supersedes_revision_then_clear_then_time() -> None:
    base = zone(revision=1)
    assert zone(revision=2).supersedes(base) and not base.supersedes(zone(revision=2))
    cleared = zone(revision=1, status="cleared")
    assert cleared.supersedes(base) and not base.supersedes(cleared)
    assert zone(revision=1, time=11.0).supersedes(base)
    assert not zone(id="other", revision=5).supersedes(base)
    # Two different bodies under the same (revision, status, time): exactly one wins.
    a = zone(revision=1, polygon=SQUARE)
    b = zone(revision=1, polygon=tuple(reversed(SQUARE)))
    assert a.supersedes(b) != b.supersedes(a)


def test_zone_keys_parse_and_the_queryable_is_the_zone_space() -> None:
    key = keys.zone_key("s1", "pond")
    assert key == "swarm/s1/zone/pond"
    assert keys.parse_key(key, "s1") == keys.ParsedKey("s1", "zone", "pond")
    assert keys.zones_query("s1") == keys.all_zones("s1") == "swarm/s1/zone/*"
    with pytest.raises(ValueError, match="zone id"):
        keys.zone_key("s1", "a*b")


def test_simple_polygons_pass_and_crossings_are_named() -> None:
    from protocol.geometry import polygon_crossing

    concave = ((0.1, 0.1), (0.5, 0.1), (0.5, 0.5), (0.3, 0.2), (0.1, 0.5))
    assert polygon_crossing(concave) is None and zone(polygon=concave).polygon == concave
    assert polygon_crossing(SQUARE) is None
    lopsided = ((0.1, 0.1), (0.4, 0.3), (0.4, 0.1), (0.1, 0.35))  # a bow tie with area
    with pytest.raises(ValidationError, match=r"crosses itself \(edges 0 and 2\)"):
        zone(polygon=lopsided)
