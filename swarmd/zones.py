"""The replicated book of operators' no-go zones: which zone replica wins, which are active.

Pure logic, like `swarmd.books`' event book: every replica applies `Zone.supersedes`, so
replicas that saw the same zones in any order hold the same ones. A zone stays in the book
once cleared (its clear must keep beating an older activation that arrives late).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.nogo import free_density, free_phik
from agents.targets import DEFAULT_RESOLUTION, Target
from protocol.models import Event, Zone
from swarmd.books import Outcome

__all__ = [
    "KEEP_OUT_MAX_FRACTION",
    "MAX_ACTIVE_ZONES",
    "MAX_ACTIVE_ZONE_VERTICES",
    "MAX_DD_KEEP_OUTS",
    "ZoneBook",
    "dd_keep_outs",
    "keep_out_radius",
    "over_budget",
    "target_density",
    "target_phik",
    "zone_polygons",
]

MAX_ACTIVE_ZONES = 32
"""No-go zones in force at once, the config's and the operators' together: every tick the
planner checks the near ones, and the target is composed again for each change."""
MAX_ACTIVE_ZONE_VERTICES = 512
"""Their vertices together. The autopilot's fence carries as many as its storage takes
(`[vehicle.mavlink] fence_max_points`, the workspace's first)."""


def over_budget(
    config: Sequence[Sequence[tuple[float, float]]], active: Iterable[Zone], zone: Zone
) -> str | None:
    """Why activating `zone` (new, or replacing the active zone of its id) would put more
    than `MAX_ACTIVE_ZONES` zones or `MAX_ACTIVE_ZONE_VERTICES` vertices in force; None if
    it fits (a clear always fits)."""
    if zone.status != "active":
        return None
    others = [z for z in active if z.id != zone.id]
    count = len(config) + len(others) + 1
    vertices = sum(len(p) for p in config) + sum(len(z.polygon) for z in others)
    vertices += len(zone.polygon)
    if count > MAX_ACTIVE_ZONES:
        return f"{count} zones in force, at most {MAX_ACTIVE_ZONES}"
    if vertices > MAX_ACTIVE_ZONE_VERTICES:
        return f"{vertices} zone vertices in force, at most {MAX_ACTIVE_ZONE_VERTICES}"
    return None


class ZoneBook:
    """The newest replica of every zone id this agent has seen."""

    def __init__(self, zones: Iterable[Zone] = ()) -> None:
        self._zones: dict[str, Zone] = {}
        for zone in zones:
            self.offer(zone)

    def preview(self, zone: Zone) -> Outcome:
        """What `offer` would answer, without changing the book."""
        current = self._zones.get(zone.id)
        if current is None:
            return Outcome.NEW
        if zone == current:
            return Outcome.DUPLICATE
        return Outcome.UPDATED if zone.supersedes(current) else Outcome.STALE

    def offer(self, zone: Zone) -> Outcome:
        outcome = self.preview(zone)
        if outcome.changed:
            self._zones[zone.id] = zone
        return outcome

    def get(self, zone_id: str) -> Zone | None:
        return self._zones.get(zone_id)

    def all(self) -> list[Zone]:
        """Every zone, cleared ones included, by id."""
        return [self._zones[k] for k in sorted(self._zones)]

    def active(self) -> list[Zone]:
        return [z for z in self.all() if z.status == "active"]

    def __len__(self) -> int:
        return len(self._zones)


def zone_polygons(
    config: Sequence[Sequence[tuple[float, float]]], zones: Iterable[Zone]
) -> tuple[FloatArray, ...]:
    """The config's polygons then the active zones' (by id), each a (V, 2) float array in
    workspace units: what `AgentCore.no_go_zones` returns."""
    polygons = [np.array(p, dtype=np.float64).reshape(-1, 2) for p in config]
    polygons += [
        np.array(z.polygon, dtype=np.float64)
        for z in sorted(zones, key=lambda z: z.id)
        if z.status == "active"
    ]
    return tuple(polygons)


def target_phik(target: Target, basis: CosineBasis, zones: Sequence[FloatArray]) -> FloatArray:
    """phi_k of `target` with zero mass inside `zones` (`agents.nogo`), as every robot flies
    it: composed on the target's own raster, so exact there. Without zones, the target's
    analytic coefficients. -> (K, K).

    Raises:
        ValueError: if the zones leave no mass (`agents.nogo.free_density`).
    """
    if not zones:
        return target.coefficients(basis)
    return free_phik(target.density(basis), basis, zones)[1]


def target_density(
    target: Target,
    basis: CosineBasis,
    zones: Sequence[FloatArray],
    resolution: int = DEFAULT_RESOLUTION,
) -> FloatArray:
    """The density `target_phik` projects: (G1, G2) on `basis.grid_axes(resolution)`, zero
    inside the zones, for figures and consoles that show what the robots fly."""
    density = target.density(basis, resolution)
    return free_density(density, basis, zones) if zones else density


KEEP_OUT_MAX_FRACTION = 0.25
"""A keep-out's radius is at most this share of the field's shorter side: a broad DD (a
large sigma) repels through the target, but never fences off most of the field."""


def keep_out_radius(event: Event, sigmas: float, lengths: tuple[float, float]) -> float:
    """The radius (workspace units) the local planner keeps clear of around a DD: `sigmas`
    standard deviations of its wider axis (`Event.sigma` holds variances), at most
    `KEEP_OUT_MAX_FRACTION` of the shorter side of the field; 0 for an EE, a cleared event
    or `sigmas` <= 0.

    Raises ValueError for a `sigmas` that is not finite.
    """
    if not math.isfinite(sigmas):
        raise ValueError(f"keep-out sigmas must be finite, got {sigmas!r}")
    if event.kind != "dd" or event.status != "active" or sigmas <= 0.0:
        return 0.0
    spread = math.sqrt(max(event.sigma))
    return min(sigmas * spread, KEEP_OUT_MAX_FRACTION * min(lengths))


# The planner checks every rollout against every keep-out, so their number bounds its work: a
# flood of 3,000 distinct signed DDs made each tick plan against 3,000 polygons (stored events
# fell from 1,237 to 113 a minute). A field has a handful of DDs; past this many, the
# heaviest, then the newest, are kept out of, and the target still repels from all of them.
MAX_DD_KEEP_OUTS = 32


def dd_keep_outs(
    events: Iterable[Event], sigmas: float, lengths: tuple[float, float]
) -> FloatArray:
    """The active DDs' keep-outs, by id, for the local planner: (D, 3) rows of (centre x,
    centre y, radius) in workspace units, the circle of `keep_out_radius` round each DD's
    position (read-only). A robot inside one drives out (the planner lets no rollout go
    deeper), none plans in. Not part of the target (the DD's density already repels) nor
    of the autopilot's fence (a DD is the operators' guess, not a wall).

    Discs, not polygons: the planner tests all of them in one pass (notes/h-disc-round8.md).

    At most `MAX_DD_KEEP_OUTS`: the heaviest DDs, then the newest, then by id.

    Raises ValueError for a `sigmas` that is not finite.
    """
    sized = [(event, keep_out_radius(event, sigmas, lengths)) for event in events]
    sized = [(event, radius) for event, radius in sized if radius > 0.0]
    if len(sized) > MAX_DD_KEEP_OUTS:
        sized.sort(key=lambda pair: (-pair[0].weight, -pair[0].time, pair[0].id))
        sized = sized[:MAX_DD_KEEP_OUTS]
    rows = [
        (float(event.position[0]), float(event.position[1]), radius)
        for event, radius in sorted(sized, key=lambda pair: pair[0].id)
    ]
    discs = np.array(rows, dtype=np.float64).reshape(-1, 3)
    discs.flags.writeable = False
    return discs
