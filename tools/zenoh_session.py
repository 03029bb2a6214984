"""The one way a tool opens a Zenoh session: `swarmd.zenoh_runtime.prepare` first, then open.

Zenoh reads its runtime configuration once, when a process opens its first session; a tool
that opens one without `prepare` gets Zenoh's own receive runtime, whose links stall for
10 s when peers are lost (see `swarmd.zenoh_runtime`).
"""

from __future__ import annotations

import json
from typing import Any

import zenoh

from swarmd import zenoh_runtime


def open_zenoh(config: dict[str, Any]) -> zenoh.Session:
    """A Zenoh session from `config` (Zenoh's JSON5 configuration as a dict), opened after
    `zenoh_runtime.prepare()` so that the process's first session gets enough receive
    workers.

    Raises:
        zenoh.ZError: Zenoh refused the configuration or could not open the session.
    """
    zenoh_runtime.prepare()
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
