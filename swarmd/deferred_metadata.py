"""A stand-in for `importlib.metadata` that loads the real module only when it is needed.

Two of the daemon's libraries import `importlib.metadata` at start for one thing each:
`mcap.writer` calls ``version("mcap")`` once to name itself in the files it writes, and
`pydantic.plugin._loader` imports ``entry_points``, which it calls only when plugins are
not disabled (the daemon disables them: `swarmd.startup_env`). The real module brings
email, zipfile, csv, tempfile and importlib.resources with it (33 modules, 2.1 MB of
RSS per daemon at 16: notes/h-proc.md). The stand-in answers ``version`` for a
distribution installed as a ``.dist-info`` directory on `sys.path` by reading its
``METADATA`` header, as the real module finds it; anything else (another function, an
attribute, a name it cannot resolve that way) loads the real module and asks it.

Installed in `sys.modules` by `install`; ``import importlib.metadata`` afterwards gets
the stand-in until the real module loads, then the real one.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import re
import sys
import types
from collections.abc import MutableMapping
from typing import Any

NAME = "importlib.metadata"


class PackageNotFoundError(ModuleNotFoundError):
    """No distribution of that name (the stand-in's; the real module raises its own)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, name=name)

    def __str__(self) -> str:
        return f"No package metadata was found for {self.name}"


def _normalize(name: str) -> str:
    """A distribution's name as `importlib.metadata` compares it (PEP 503, ``_`` joined)."""
    return re.sub(r"[-_.]+", "-", name).lower().replace("-", "_")


def version_from_dist_info(name: str) -> str | None:
    """The ``Version`` of distribution `name` from the first ``NAME-*.dist-info/METADATA``
    on `sys.path` (in path order, as the real module searches it); None where the answer
    needs the real module (a zip or egg on the path, another metadata finder, no match)."""
    if any(
        hasattr(finder, "find_distributions") and finder is not _path_finder()
        for finder in sys.meta_path
    ):
        return None
    wanted = _normalize(name)
    for entry in sys.path:
        folder = entry or "."
        if not os.path.isdir(folder):
            if os.path.exists(folder):
                return None  # a zip file or an egg: the real module's reading
            continue
        try:
            children = os.listdir(folder)
        except OSError:
            continue
        for child in children:
            low = child.lower()
            base, _, rest = low.partition("-")
            if low.endswith(".egg-info") and _normalize(base) == wanted:
                return None
            if not low.endswith(".dist-info") or not rest or _normalize(base) != wanted:
                continue
            return _read_version(os.path.join(folder, child, "METADATA"))
    return None


def _path_finder() -> Any:
    return importlib.machinery.PathFinder


def _read_version(metadata: str) -> str | None:
    """The first ``Version:`` header of a METADATA file (its headers end at a blank line)."""
    try:
        with open(metadata, encoding="utf-8") as f:
            for line in f:
                if not line.strip():
                    break
                key, sep, value = line.partition(":")
                if sep and key.strip().lower() == "version":
                    return value.strip()
    except OSError:
        return None
    return None


def load_real() -> types.ModuleType:
    """The real `importlib.metadata`, imported now if the stand-in is still in its place."""
    current = sys.modules.get(NAME)
    if isinstance(current, DeferredMetadata):
        del sys.modules[NAME]
    return importlib.import_module(NAME)


def version(distribution_name: str) -> str:
    """The version string of `distribution_name` (`importlib.metadata.version`).

    Raises:
        PackageNotFoundError: no such distribution is installed.
    """
    found = version_from_dist_info(distribution_name)
    if found is not None:
        return found
    real = load_real()
    try:
        return str(real.version(distribution_name))
    except real.PackageNotFoundError as exc:
        raise PackageNotFoundError(distribution_name) from exc


def entry_points(**params: Any) -> Any:
    """`importlib.metadata.entry_points`, from the real module (loaded now)."""
    return load_real().entry_points(**params)


class DeferredMetadata(types.ModuleType):
    """The stand-in module: `version`, `entry_points`, `PackageNotFoundError` here; every
    other name from the real module (loaded on first use)."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            # The import system and tools probe dunders (``__file__``, ``__all__``): a
            # probe must not load the real module.
            raise AttributeError(name)
        return getattr(load_real(), name)


def install(modules: MutableMapping[str, Any] | None = None) -> bool:
    """Put the stand-in in `modules` (default `sys.modules`) unless the real module is
    imported already; return whether it was put there."""
    mods: MutableMapping[str, Any] = sys.modules if modules is None else modules
    if NAME in mods:
        return False
    stand_in = DeferredMetadata(NAME, __doc__)
    # A package, as the real one: ``import importlib.metadata._meta`` finds its files, and
    # `importlib.util.find_spec` finds a spec (a module without one makes it raise).
    stand_in.__path__ = [os.path.join(os.path.dirname(importlib.__file__), "metadata")]
    stand_in.__spec__ = importlib.machinery.ModuleSpec(NAME, None, is_package=True)
    stand_in.__spec__.submodule_search_locations = stand_in.__path__
    stand_in.version = version  # type: ignore[attr-defined]
    stand_in.entry_points = entry_points  # type: ignore[attr-defined]
    stand_in.PackageNotFoundError = PackageNotFoundError  # type: ignore[attr-defined]
    mods[NAME] = stand_in
    if modules is None:
        # `import importlib.metadata` binds the package's attribute; the real import
        # replaces it.
        importlib.metadata = stand_in
    return True
