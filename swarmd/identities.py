"""Who may be a swarm member: the kinds of identity and the names a certificate may carry.

A name is a robot's agent id, an operator's or a router's name; it becomes a certificate's
CN and the subject Zenoh's access control matches on.
"""

from __future__ import annotations

import re
from typing import Literal

IdentityKind = Literal["robot", "operator", "router"]
IDENTITY_KINDS: tuple[IdentityKind, ...] = ("robot", "operator", "router")

NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def validate_name(name: str, what: str = "name") -> str:
    if not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"bad {what} {name!r}: use 1-64 letters, digits, '_', '.', '-', "
            "starting with a letter or digit"
        )
    return name
