"""The file format (``swarmd-mcap/1``): names, channels and their JSON Schemas, the header's
settings codec and the code version a log was written with. See `swarmd.recorder`."""

from __future__ import annotations

import json
import sys
from dataclasses import fields
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from agents.dynamics import make_dynamics
from agents.roles import Role
from swarmd.core import CoreSettings
from swarmd.recorder.inputs import (
    BATCHED_TOPICS,
    BINARY_INPUTS,
    INPUT_RECORDS,
    MSGPACK,
    RESULT_RECORDS,
)
from swarmd.recorder.location import LOCATION_FIX_SCHEMA, TOPIC_LOCATION
from swarmd.recorder.records import PhiChange, Record, Rejection, Timing
from swarmd.workspace import Workspace

if TYPE_CHECKING:
    from mcap.writer import Writer

FORMAT = "swarmd-mcap/3"
"""2: JSON snapshots, c_k and state inputs in msgpack, None results not written.
3: a tick's received inputs in one ``/swarmd/in/received_batch`` message."""
READABLE_FORMATS = ("swarmd-mcap/2", FORMAT)
"""The formats the reader reads (3 adds the batch channel; the rest is unchanged)."""
HEADER = "swarmd.header"
SUFFIX = ".mcap"
CHUNK_SIZE = 64 * 1024

TOPIC_PHI = "/swarmd/phi"
TOPIC_REJECTION = "/swarmd/rejection"
TOPIC_TIMING = "/swarmd/timing"

RECORD_TYPES: dict[str, type[Record]] = {
    **INPUT_RECORDS,
    **RESULT_RECORDS,
    TOPIC_PHI: PhiChange,
    TOPIC_REJECTION: Rejection,
    TOPIC_TIMING: Timing,
}
"""Every JSON swarmd channel and the model of its messages (`BINARY_INPUTS` are the rest)."""


@cache
def schemas() -> dict[str, tuple[str, bytes]]:
    """topic -> (schema name, JSON Schema bytes), generated from the record models."""
    out = {
        topic: (f"swarmd.{model.__name__}", json.dumps(model.model_json_schema()).encode())
        for topic, model in RECORD_TYPES.items()
    }
    out[TOPIC_LOCATION] = ("foxglove.LocationFix", json.dumps(LOCATION_FIX_SCHEMA).encode())
    return out


def register_channels(writer: Writer) -> dict[str, int]:
    """Registers every swarmd channel with its JSON Schema; returns topic -> channel id."""
    channels = {}
    for topic, (name, schema) in schemas().items():
        schema_id = writer.register_schema(name=name, encoding="jsonschema", data=schema)
        channels[topic] = writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
    for topic, encoding in BINARY_INPUTS.items():
        channels[topic] = writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=0
        )
    for topic in BATCHED_TOPICS:
        channels[topic] = writer.register_channel(
            topic=topic, message_encoding=MSGPACK, schema_id=0
        )
    return channels


# -- settings -------------------------------------------------------------------------------


def settings_to_dict(settings: CoreSettings) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(settings):
        value = getattr(settings, f.name)
        if f.name == "role":
            value = value.describe()
        elif f.name == "dynamics":
            model = cast(Any, value)
            value = {"model": model.name, **{g.name: getattr(model, g.name) for g in fields(model)}}
        elif f.name == "workspace":
            value = {"width": value.width, "height": value.height}
        elif f.name == "controller_options":
            value = dict(value)
        out[f.name] = value
    return out


def settings_from_dict(data: dict[str, Any]) -> CoreSettings:
    """The CoreSettings a header describes; raises ValueError/TypeError if it cannot."""
    data = dict(data)
    dynamics = dict(data.pop("dynamics"))
    workspace = data.pop("workspace")
    # JSON has no tuples: the zones come back as lists of lists.
    zones = tuple(tuple((x, y) for x, y in polygon) for polygon in data.pop("no_go_zones", ()))
    return CoreSettings(
        no_go_zones=zones,
        role=Role(**data.pop("role")),
        dynamics=make_dynamics(dynamics.pop("model"), **dynamics),
        workspace=Workspace(workspace["width"], workspace["height"]),
        **data,
    )


# -- versions ---------------------------------------------------------------------------


@cache
def code_version() -> dict[str, str]:
    """The package version and `git describe` of the source tree, when it is a checkout."""
    try:
        from importlib.metadata import version

        package = version("swarmd")
    except Exception:
        package = "unknown"
    git = ""
    root = Path(__file__).resolve().parents[2]
    if (root / ".git").exists():
        import subprocess  # here: a robot's install has no .git, and no need of it (0.4 MB)

        try:
            done = subprocess.run(
                ["git", "describe", "--always", "--dirty", "--tags"],
                cwd=root,
                capture_output=True,
                text=True,
                timeout=2.0,
            )
            git = done.stdout.strip() if done.returncode == 0 else ""
        except (OSError, subprocess.SubprocessError):
            git = ""
    import numpy

    return {
        "version": package,
        "git": git,
        "source": source_hash(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
    }


def source_hash() -> str:
    """A hash of the code a core's decisions depend on, uncommitted edits included."""
    import hashlib

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[2]
    for package in ("agents", "protocol", "swarmd"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
