"""Modules loaded on first use, for the ones a robot may never need.

`cryptography` costs a daemon about 9 MB of RSS (its Rust extension and OpenSSL), and an
unsigned swarm without TLS files never calls it: `swarmd.security` and `swarmd.signing`
name it through `lazy_module`, so it loads the first time a certificate or signature is
touched.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType


def lazy_module(name: str) -> ModuleType:
    """The module `name`, executed at its first attribute access (its parent packages now).

    Raises:
        ModuleNotFoundError: no module `name` is installed.
    """
    loaded = sys.modules.get(name)
    if loaded is not None:
        return loaded
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"no module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
