"""Modules loaded on first use, for the ones a robot may never need.

`cryptography` costs a daemon about 9 MB of RSS (its Rust extension and OpenSSL), and an
unsigned swarm without TLS files never calls it: `swarmd.security` and `swarmd.signing`
name it through `lazy_module`, so it loads the first time a certificate or signature is
touched.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


class _LazyModule(ModuleType):
    """Stands for module `name` and imports it at the first attribute asked for.

    Never put in `sys.modules` (tools that walk it, such as hypothesis, would load
    everything, and a real import of the same name must find the real module).
    """

    def __init__(self, name: str) -> None:
        super().__init__(name)

    def __getattr__(self, attribute: str) -> Any:
        # Only called for what is not found the normal way: before the first import.
        module = importlib.import_module(self.__name__)
        self.__dict__.update(module.__dict__)
        return getattr(module, attribute)


def lazy_module(name: str) -> ModuleType:
    """A stand-in for module `name` that imports it when first used.

    A missing module raises `ModuleNotFoundError` at that first use, not here.
    """
    return _LazyModule(name)
