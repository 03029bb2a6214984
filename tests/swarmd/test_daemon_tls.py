"""Daemons with mutual TLS and access control from real certificates (issue #8).

Two robots and an operator, each with a certificate from the swarm's CA made by
`swarmctl keys`; every node carries the ACL generated from the identities. A robot's
certificate cannot command the swarm; the operator's can.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh
from fleet_support import Fleet

from protocol import codec, keys
from protocol.models import AgentState, ControlRequest, OperatorCommand, Region
from swarmd.admission import relay_payload
from swarmd.bus import close_session, zenoh_config_dict
from swarmd.config import ZenohConfig
from swarmd.signing import Signer
from tools.cli import main as swarmctl
from tools.ops.client import collect_states
from tools.sim.fleet import dump_toml, free_ports

pytestmark = pytest.mark.slow
SWARM = "t8"


def run(args: list[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        swarmctl(args)
    assert exit_.value.code == 0


def session_for(key_dir: Path, kind: str, name: str, endpoints: list[str]) -> zenoh.Session:
    tls = {
        "ca": str(key_dir / "ca.crt"),
        "cert": str(key_dir / kind / f"{name}.crt"),
        "key": str(key_dir / kind / f"{name}.key"),
    }
    config = ZenohConfig.model_validate({"listen": [], "connect": endpoints, "tls": tls})
    return zenoh.open(zenoh.Config.from_json5(json.dumps(zenoh_config_dict(config, SWARM))))


def states(session: zenoh.Session, seconds: float) -> dict[str, AgentState]:
    return collect_states(session, SWARM, seconds)


def test_tls_swarm_obeys_operators_only(tmp_path: Path) -> None:
    key_dir = tmp_path / "keys"
    run(["keys", "init", "--dir", str(key_dir)])
    for robot in ("r1", "r2"):
        run(["keys", "robot", robot, "--dir", str(key_dir)])
    run(["keys", "operator", "alice", "--dir", str(key_dir)])
    ports = free_ports(2)
    fleet = Fleet(tmp_path, SWARM, [])
    for robot, port, other in (("r1", ports[0], ports[1]), ("r2", ports[1], ports[0])):
        fleet.add(
            robot,
            port=port,
            zenoh={
                "listen": [f"tls/127.0.0.1:{port}"],
                "connect": [f"tls/127.0.0.1:{other}"],
                "tls": {
                    "ca": str(key_dir / "ca.crt"),
                    "cert": str(key_dir / "robots" / f"{robot}.crt"),
                    "key": str(key_dir / "robots" / f"{robot}.key"),
                },
                "acl": {"robots": ["r1", "r2"], "operators": ["alice"]},
            },
        )
    endpoints = [f"tls/127.0.0.1:{p}" for p in ports]
    fleet.start()
    try:
        operator = session_for(key_dir, "operators", "alice", endpoints)
        try:
            deadline = time.monotonic() + 30
            seen: dict[str, AgentState] = {}
            while time.monotonic() < deadline:
                seen = states(operator, 1.0)
                if len(seen) == 2 and all(len(s.peers) == 1 for s in seen.values()):
                    break
            assert sorted(seen) == ["r1", "r2"], fleet.logs()
            assert all(len(s.peers) == 1 for s in seen.values()), "robots link over mTLS"
        finally:
            close_session(operator)

        # A robot's certificate claiming to be the operator: the ACL drops the command.
        impostor = session_for(key_dir, "robots", "r1", endpoints)
        try:
            forged = OperatorCommand(
                id="forged",
                operator="alice",
                time=time.time(),
                action="set",
                regions=(Region(points=((0.5, 0.5),)),),
                revision=99,
            )
            impostor.put(keys.command_key(SWARM, "alice"), codec.encode(forged))
            # On its own relay key (which the ACL lets it use) and signed with its own
            # key: relayed bytes are judged by their signature, and a robot may not
            # originate a command.
            robot_signer = Signer.from_files(
                key_dir / "robots" / "r1.sign.crt", key_dir / "robots" / "r1.sign.key"
            )
            signed_forgery = robot_signer.sign(forged.model_copy(update={"operator": "r1"}))
            impostor.put(
                keys.relay_key(SWARM, "r1"),
                relay_payload(keys.command_key(SWARM, "r1"), signed_forgery),
            )
            unsigned = relay_payload(keys.command_key(SWARM, "alice"), codec.encode(forged))
            impostor.put(keys.relay_key(SWARM, "r1"), unsigned)
            # Control from the robot's certificate: unsigned in alice's name, and signed
            # with its own key (a robot may not originate control). Neither holds r2.
            hold = ControlRequest(agent="r2", operator="alice", time=time.time(), action="hold")
            answers: list[bytes] = []
            for body in (
                codec.encode(hold),
                robot_signer.sign(hold.model_copy(update={"operator": "r1"})),
            ):
                for reply in impostor.get(keys.control_key(SWARM, "r2"), payload=body, timeout=3):
                    if reply.ok is not None:
                        answers.append(reply.ok.payload.to_bytes())
            assert not any(a.startswith(b"ok") for a in answers), answers
            time.sleep(1.5)
        finally:
            close_session(impostor)

        config = tmp_path / "alice.toml"
        config.write_text(
            dump_toml(
                {
                    "swarm": SWARM,
                    "operator": "alice",
                    "workspace": {"width_m": 20.0, "height_m": 20.0},
                    "zenoh": {
                        "connect": endpoints,
                        "tls": {
                            "ca": str(key_dir / "ca.crt"),
                            "cert": str(key_dir / "operators" / "alice.crt"),
                            "key": str(key_dir / "operators" / "alice.key"),
                        },
                    },
                    "security": {
                        "signing_cert": str(key_dir / "operators" / "alice.sign.crt"),
                        "signing_key": str(key_dir / "operators" / "alice.sign.key"),
                    },
                }
            )
        )
        watcher = session_for(key_dir, "operators", "alice", endpoints)
        try:
            assert all(s.command_id is None for s in states(watcher, 1.0).values())
            run(
                [
                    "command",
                    "region",
                    "--polygon",
                    "0.1,0.1 0.5,0.1 0.5,0.5",
                    "--id",
                    "shade",
                    "--config",
                    str(config),
                ]
            )
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                got = states(watcher, 0.5)
                if len(got) == 2 and all(s.command_id == "shade" for s in got.values()):
                    break
            assert all(s.command_id == "shade" for s in got.values()), fleet.logs()
            logs = fleet.logs()
            assert "cmd:wrong_role" in logs and "cmd:unsigned" in logs, logs
            # No robot's control request was obeyed (the ACL or the signature refused it).
            assert "asks to hold" not in fleet.daemons["r2"].log_text(), logs
        finally:
            close_session(watcher)
    finally:
        fleet.stop_all()
