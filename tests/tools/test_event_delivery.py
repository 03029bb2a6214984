"""`swarmctl` confirms that a daemon holds what it sent (events, commands, zones).

Real daemons on loopback for the confirmed case; for the lost case a bare Zenoh session
that shows a live robot's liveliness token but stores nothing (so the put reaches no
daemon); for the unreachable case nothing at all on the port.
"""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
import zenoh
from fleet_support import Fleet, Observer, connect_args, observed, run_swarmctl

from protocol import keys
from swarmd.bus import close_session
from tools.ops.client import fetch_commands, fetch_events, fetch_zones
from tools.sim.fleet import free_ports

pytestmark = pytest.mark.slow
SWARM = "delivery"
AGENTS = ["d1", "d2"]
NOT_DELIVERED = 3


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Observer]]:
    fleet = Fleet(tmp_path_factory.mktemp("delivery"), SWARM, AGENTS)
    with observed(fleet) as observer:
        yield fleet, observer


@pytest.fixture
def ghost() -> Iterator[str]:
    """The endpoint of a session that says a robot `ghost` is alive and stores nothing."""
    (port,) = free_ports(1)
    endpoint = f"tcp/127.0.0.1:{port}"
    config = {
        "mode": "peer",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
    }
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    token = session.liveliness().declare_token(keys.alive_key(SWARM, "ghost"))
    try:
        yield endpoint
    finally:
        token.undeclare()
        close_session(session)


def test_an_event_is_held_by_a_daemon_when_the_command_returns(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    code, out, err = run_swarmctl(
        ["event", "ee", "--at", "0.3,0.3", "--id", "ee-held", *connect_args(fleet)], capsys
    )
    assert code == 0, err
    assert "ee-held" in out and "held by a daemon after" in out
    # Confirmed means a daemon answers the events query with it now, not eventually.
    assert "ee-held" in fetch_events(observer.session, SWARM, timeout=3.0)
    code, out, err = run_swarmctl(["event", "clear", "ee-held", *connect_args(fleet)], capsys)
    assert code == 0 and "held by a daemon" in out, err
    assert fetch_events(observer.session, SWARM, timeout=3.0)["ee-held"].status == "cleared"


def test_commands_and_zones_are_confirmed_too(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    code, out, err = run_swarmctl(
        ["command", "region", "--points", "0.2,0.2 0.4,0.4", *connect_args(fleet)], capsys
    )
    assert code == 0 and "held by a daemon after" in out, err
    assert "operator" in fetch_commands(observer.session, SWARM, timeout=3.0)
    polygon = ["--polygon", "0.6,0.6 0.8,0.6 0.7,0.8"]
    code, out, err = run_swarmctl(
        ["zone", "add", "--id", "z-held", *polygon, *connect_args(fleet)], capsys
    )
    assert code == 0 and "held by a daemon after" in out, err
    assert "z-held" in fetch_zones(observer.session, SWARM, timeout=3.0)


def test_a_put_no_daemon_stores_is_exit_3_in_one_line(
    ghost: str, capsys: pytest.CaptureFixture[str]
) -> None:
    target = ["--swarm", SWARM, "--connect", ghost]
    for args in (
        ["event", "dd", "--at", "0.5,0.5", "--id", "dd-lost", "--wait-s", "4", *target],
        ["command", "clear", "--wait-s", "4", *target],
        [
            "zone",
            "add",
            "--id",
            "z-lost",
            "--polygon",
            "0.1,0.1 0.3,0.1 0.2,0.3",
            "--wait-s",
            "4",
            *target,
        ],
    ):
        code, out, err = run_swarmctl(args, capsys)
        assert code == NOT_DELIVERED, (args, out, err)
        line = one_line(err)
        assert "not delivered" in line and "within 4 s" in line, line
        sent = int(line.split("(sent ")[1].split()[0])
        assert sent >= 2, line  # it put again while it waited


def test_no_wait_keeps_the_fire_and_forget_put(
    ghost: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run_swarmctl(
        ["event", "ee", "--at", "0.5,0.5", "--no-wait", "--swarm", SWARM, "--connect", ghost],
        capsys,
    )
    assert code == 0, err
    assert "sent to swarm" in out and "held by" not in out


def test_no_daemon_at_all_is_a_one_line_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    (port,) = free_ports(1)
    target = ["--swarm", SWARM, "--connect", f"tcp/127.0.0.1:{port}"]
    for args in (["event", "ee", "--at", "0.5,0.5", *target], ["command", "clear", *target]):
        code, _, err = run_swarmctl(args, capsys)
        assert code == 2, err
        assert f"no swarm '{SWARM}' reachable" in one_line(err)


@pytest.mark.parametrize("wait_s", ["0", "1e9", "nan"])
def test_wait_s_must_be_positive_and_bounded(
    wait_s: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run_swarmctl(
        [
            "event",
            "ee",
            "--at",
            "0.5,0.5",
            "--wait-s",
            wait_s,
            "--swarm",
            SWARM,
            "--connect",
            "tcp/127.0.0.1:9",
        ],
        capsys,
    )
    assert code == 2 and "--wait-s" in err and "Traceback" not in err
