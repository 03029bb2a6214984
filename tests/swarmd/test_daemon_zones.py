"""No-go zones between real daemons over real Zenoh on loopback: `swarmctl zone` in, every
daemon takes, stores and serves the zone; a late joiner fetches it; a restart restores it."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fleet_support import Fleet, Observer, connect_args, observed, run_swarmctl

from protocol import codec
from protocol.models import Zone
from protocol.signed import unwrap
from swarmd.store import read_records

pytestmark = pytest.mark.slow
SWARM = "tz"
AGENTS = ["z1", "z2", "z3"]
SQUARE = "0.3,0.3 0.6,0.3 0.6,0.6 0.3,0.6"


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Observer]]:
    root = tmp_path_factory.mktemp("zones")
    # z1 also has a zone of its own in its config (a pond on its site map).
    pond = {"zones": [{"id": "pond", "polygon_m": [[1.0, 1.0], [4.0, 1.0], [2.0, 4.0]]}]}
    fleet = Fleet(root, SWARM, AGENTS, overrides={"z1": pond})
    with observed(fleet, timeout=40.0) as observer:
        yield fleet, observer


def stored_zone(root: Path, agent: str, zone_id: str, timeout: float = 10.0) -> Zone | None:
    deadline = time.monotonic() + timeout
    while True:
        record = read_records(root / f"{agent}-data").get(("zone", zone_id))
        if record is not None or time.monotonic() > deadline:
            return None if record is None else codec.decode(unwrap(record.wire), Zone)
        time.sleep(0.1)


def test_a_zone_reaches_every_daemon_a_late_joiner_and_a_restart(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    before = {a: s.phi_revision for a, s in observer.fresh().items()}
    args = ["zone", "add", "--id", "rocks", "--polygon", *SQUARE.split(), "--operator", "tablet"]
    code, out, err = run_swarmctl([*args, *connect_args(fleet)], capsys)
    assert code == 0, err
    assert "zone rocks (4 vertices, rev 0)" in out
    observer.wait_for(
        lambda s: all(s[a].phi_revision > before[a] for a in AGENTS),
        20.0,
        "every daemon to recompose phi for the zone",
        fleet,
    )
    for agent in AGENTS:
        zone = stored_zone(fleet.root, agent, "rocks")
        assert zone is not None and zone.status == "active" and zone.operator == "tablet"
    code, out, err = run_swarmctl(["zone", "list", *connect_args(fleet)], capsys)
    assert code == 0 and "rocks" in out and "active" in out, err

    # A late joiner fetches it from the others (anti-entropy), and stores it.
    late = fleet.add("z4")
    late.start()
    observer.wait_for(lambda s: "z4" in s, 30.0, "the late joiner to run", fleet)
    zone = stored_zone(fleet.root, "z4", "rocks", timeout=20.0)
    assert zone is not None and zone.status == "active"

    # A clear reaches everyone, the late joiner included.
    code, out, err = run_swarmctl(
        ["zone", "clear", "--id", "rocks", "--operator", "tablet", *connect_args(fleet)], capsys
    )
    assert code == 0 and "rocks cleared (revision 1)" in out, err
    deadline = time.monotonic() + 20.0
    for agent in [*AGENTS, "z4"]:
        zone = stored_zone(fleet.root, agent, "rocks")
        while zone is not None and zone.revision < 1 and time.monotonic() < deadline:
            time.sleep(0.1)
            zone = stored_zone(fleet.root, agent, "rocks")
        assert zone is not None and zone.status == "cleared", agent

    # A restart restores the zone from the store, through admission.
    assert late.terminate() == 0
    late.start()
    deadline = time.monotonic() + 30.0
    while "1 zones from" not in late.log_text() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "restored 0 events and 0 commands, 1 zones" in late.log_text(), late.log_text()
    assert late.terminate() == 0
    del fleet.daemons["z4"], fleet.ports["z4"]


def test_zone_mistakes_are_one_line(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, _ = swarm
    cases = [
        (["zone", "clear", "--id", "nope"], "no active zone 'nope'"),
        (["zone", "add", "--id", "z", "--polygon", "0.1,0.1", "1.5,0.1", "0.2,0.3"],
         "outside the workspace"),
        (["zone", "add", "--id", "z", "--polygon", "0.1,0.1", "0.2,0.2"], "zone polygon"),
        (["zone", "add", "--id", "z", "--polygon", "0.1,0.1", "0.2,0.2", "0.3,0.3"], "area"),
        (["zone", "add", "--id", "a*b", "--polygon", SQUARE], "--id: zone id"),
        (["zone", "add", "--id", "z"], "give the vertices"),
        (["zone", "add", "--id", "z", "--lonlat", "8.0,47.0 8.1,47.0 8.0,47.1"],
         "need a --config"),
    ]  # fmt: skip
    for args, message in cases:
        code, _, err = run_swarmctl([*args, *connect_args(fleet)], capsys)
        assert code == 2 and message in err, (args, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_config_zone_is_reported_at_start(swarm: tuple[Fleet, Observer]) -> None:
    fleet, _ = swarm
    assert "1 no-go zones from the config" in fleet.daemons["z1"].log_text()
