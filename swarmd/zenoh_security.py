"""The Zenoh configuration built on the swarm PKI (`swarmd.security`): mutual TLS and access
control.

Zenoh's ACL applies only on the node that carries it, on messages crossing its links; every
robot (and any router) must therefore load the same `access_control` section. Traffic from a
node's own session never crosses a link and is not filtered there.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from swarmd.identities import validate_name

# Every message kind Zenoh 1.10's ACL accepts (anything else fails config parsing).
ACL_MESSAGES: tuple[str, ...] = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def tls_config(ca: str | Path, cert: str | Path, key: str | Path) -> dict[str, Any]:
    """Config fragment (rooted at the config's top) for mutual TLS in peer or router mode.

    Paths are made absolute because Zenoh resolves them against the working directory, which
    under systemd is `/`. Listen/connect endpoints must then be `tls/...`.
    """
    paths = {}
    for what, p in (("CA certificate", ca), ("certificate", cert), ("private key", key)):
        path = Path(p).expanduser().absolute()
        if not path.is_file():
            raise FileNotFoundError(f"{what} {path} does not exist")
        paths[what] = str(path)
    return {
        "transport": {
            "link": {
                # Only TLS links: a plain tcp/ endpoint would bypass the certificates.
                "protocols": ["tls"],
                "tls": {
                    "root_ca_certificate": paths["CA certificate"],
                    "listen_certificate": paths["certificate"],
                    "listen_private_key": paths["private key"],
                    "connect_certificate": paths["certificate"],
                    "connect_private_key": paths["private key"],
                    "enable_mtls": True,
                    # Peers are dialled by IP and robots change addresses; identity comes
                    # from the CA signature and the CN, not from the host name.
                    "verify_name_on_connect": False,
                    # Not True: with the lowlatency transport, closing such a link panics
                    # zenoh 1.10.2's rx thread ("handle should be set", tls.rs:192; seen in
                    # tests/swarmd/test_daemon_tls.py). An expired certificate is still
                    # refused at the next handshake, and every signed message is checked
                    # against its signer's certificate validity (`swarmd.signing`).
                    "close_link_on_expiration": False,
                },
            }
        }
    }


def _swarm_key(swarm: str, *chunks: str) -> str:
    return "/".join(("swarm", swarm, *chunks))


def access_control_config(
    swarm: str,
    robots: Iterable[str],
    operators: Iterable[str],
    routers: Iterable[str] = (),
) -> dict[str, Any]:
    """Zenoh `access_control` section (default deny) for one swarm; place it at the root.

    Key space (`S` = swarm, `R` = a robot, `O` = an operator):
      swarm/S/agent/R/**   robot R's own state, queryables and replies
      swarm/S/alive/R      robot R's liveliness token (and last-will puts)
      swarm/S/event/**     events: any member may put, robots may serve queries on them
      swarm/S/cmd/O[/**]   commands from operator O; robots must never be able to put these
      swarm/S/ctl/**       operator control
    Everyone may subscribe to and query the whole swarm. Routers are trusted relays: they
    forward other members' traffic under their own CN, so the per-member checks happen on
    the router (which must carry this same section) and a member allows a router everything
    in the swarm. Egress is open to members: what leaves a node was put by its own session
    or, on a router, already passed ingress.
    """
    validate_name(swarm, "swarm name")
    robot_names = [validate_name(n, "robot name") for n in robots]
    operator_names = [validate_name(n, "operator name") for n in operators]
    router_names = [validate_name(n, "router name") for n in routers]
    everyone = [*robot_names, *operator_names, *router_names]
    duplicates = sorted({n for n in everyone if everyone.count(n) > 1})
    if duplicates:
        # The ACL can only match the CN, so one name in two roles would get both.
        raise ValueError(f"names used more than once across roles: {', '.join(duplicates)}")

    everything = [_swarm_key(swarm, "**")]
    events = [_swarm_key(swarm, "event", "**")]
    read = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]

    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def rule(rule_id: str, flows: list[str], messages: list[str], keys: list[str]) -> str:
        rules.append(
            {
                "id": rule_id,
                "permission": "allow",
                "flows": flows,
                "messages": messages,
                "key_exprs": keys,
            }
        )
        return rule_id

    def subject(kind: str, name: str) -> str:
        subject_id = f"{kind}:{name}"
        subjects.append({"id": subject_id, "cert_common_names": [name]})
        return subject_id

    if not everyone:
        return {"enabled": True, "default_permission": "deny"}

    shared = [
        rule("egress-all", ["egress"], list(ACL_MESSAGES), everything),
        rule("read-swarm", ["ingress"], read, everything),
        rule("put-events", ["ingress"], ["put"], events),
    ]
    # Late joiners catch up by querying the event and command spaces, and every robot answers
    # from its store: replies carry keys under event/** and cmd/**. A robot may serve a
    # command it stored, never put one (operators alone put on cmd/<operator>).
    robot_events = rule(
        "robot-serve-store",
        ["ingress"],
        ["declare_queryable", "reply"],
        [*events, _swarm_key(swarm, "cmd", "**")],
    )

    for name in robot_names:
        own = [_swarm_key(swarm, "agent", name, "**")]
        alive = [_swarm_key(swarm, "alive", name)]
        own_rule = rule(
            f"robot-own:{name}",
            ["ingress"],
            ["put", "delete", "declare_queryable", "reply", "liveliness_token"],
            [*own, *alive, _swarm_key(swarm, "ctl", name)],
        )
        policies.append(
            {
                "id": f"robot:{name}",
                "subjects": [subject("robot", name)],
                "rules": [*shared, robot_events, own_rule],
            }
        )

    for name in operator_names:
        cmd = [_swarm_key(swarm, "cmd", name), _swarm_key(swarm, "cmd", name, "**")]
        ctl = [_swarm_key(swarm, "ctl", "**")]
        op_rule = rule(f"operator-cmd:{name}", ["ingress"], ["put"], cmd + ctl)
        policies.append(
            {
                "id": f"operator:{name}",
                "subjects": [subject("operator", name)],
                "rules": [*shared, op_rule],
            }
        )

    if router_names:
        relay = rule("router-relay", ["ingress"], list(ACL_MESSAGES), everything)
        policies.append(
            {
                "id": "routers",
                "subjects": [subject("router", n) for n in router_names],
                "rules": [shared[0], relay],
            }
        )

    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def deep_merge(base: Mapping[str, Any], fragment: Mapping[str, Any]) -> dict[str, Any]:
    """`base` updated with `fragment`, nested dicts merged, everything else replaced."""
    out: dict[str, Any] = dict(base)
    for k, v in fragment.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out
