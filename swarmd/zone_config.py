"""No-go zones in the config: `[[zones]]` tables, in workspace units, metres or GeoJSON.

Each zone gives exactly one of::

    [[zones]]
    id = "pond"                                  # optional, for messages
    polygon = [[0.2, 0.2], [0.4, 0.2], [0.3, 0.4]]   # workspace units (longer side = 1)

    [[zones]]
    polygon_m = [[4.0, 4.0], [8.0, 4.0], [6.0, 8.0]]  # local (east, north) metres

    [[zones]]
    geojson = '{"type": "Polygon", "coordinates": [[[lon, lat], ...]]}'  # WGS84, inline

    [[zones]]
    geojson_file = "zones.geojson"               # a Polygon, MultiPolygon, Feature or
                                                 # FeatureCollection of them (WGS84)

GeoJSON positions are (longitude, latitude) in degrees (RFC 7946); `swarmd.geodesy` maps
them to the workspace's metres, so it needs a workspace on the globe. Only a polygon's outer
ring counts (a hole in a no-go zone is still no place for a robot), and a repeated closing
vertex is dropped. Every vertex must lie in the workspace; the result is
`CoreSettings.no_go_zones`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from protocol.geometry import polygon_area, polygon_crossing
from protocol.models import MIN_ZONE_AREA
from swarmd.geodesy import GeoFrame
from swarmd.workspace import Workspace

__all__ = ["Polygon", "ZoneConfig", "no_go_polygons"]

Polygon = tuple[tuple[float, float], ...]
"""Vertices (x, y) in workspace units."""

_FORMS = ("polygon", "polygon_m", "geojson", "geojson_file")


class ZoneConfig(BaseModel):
    """One `[[zones]]` table."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str = Field("", max_length=64)
    polygon: list[tuple[float, float]] | None = Field(None, min_length=3)
    """Vertices in workspace units."""
    polygon_m: list[tuple[float, float]] | None = Field(None, min_length=3)
    """Vertices in local (east, north) metres from the workspace's south-west corner."""
    geojson: str | None = None
    """A GeoJSON geometry or feature, inline (WGS84 lon/lat)."""
    geojson_file: Path | None = None
    """A GeoJSON file (WGS84 lon/lat)."""

    @model_validator(mode="after")
    def _one_form(self) -> ZoneConfig:
        given = [name for name in _FORMS if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(
                f"a zone needs exactly one of {', '.join(_FORMS)}; got "
                f"{', '.join(given) if given else 'none'}"
            )
        return self

    def name(self, index: int) -> str:
        return f"zones[{index}]" + (f" ({self.id})" if self.id else "")

    def polygons(self, workspace: Workspace, frame: GeoFrame | None) -> list[Polygon]:
        """This zone's polygons in workspace units (a GeoJSON may hold several).

        Raises:
            ValueError: on a GeoJSON that is not a (multi)polygon or cannot be read, or
                GeoJSON without a workspace on the globe.
        """
        if self.polygon is not None:
            return [tuple((float(x), float(y)) for x, y in self.polygon)]
        if self.polygon_m is not None:
            return [tuple(workspace.to_units((e, n)) for e, n in self.polygon_m)]
        if self.geojson is not None:
            try:
                document = json.loads(self.geojson)
            except json.JSONDecodeError as err:
                raise ValueError(f"geojson is not JSON: {err}") from None
        else:
            assert self.geojson_file is not None
            try:
                document = json.loads(self.geojson_file.read_text())
            except OSError as err:
                raise ValueError(f"cannot read {self.geojson_file}: {err.strerror}") from None
            except json.JSONDecodeError as err:
                raise ValueError(f"{self.geojson_file} is not JSON: {err}") from None
        if frame is None:
            raise ValueError(
                "GeoJSON zones need the workspace on the globe (sw_/ne_ corners or "
                "origin_lat/origin_lon)"
            )
        out = []
        for ring in _outer_rings(document):
            out.append(tuple(workspace.to_units(frame.to_en(lat, lon)) for lon, lat in ring))
        if not out:
            raise ValueError("the GeoJSON holds no polygon")
        return out


def _outer_rings(document: Any) -> Iterator[list[tuple[float, float]]]:
    """Every polygon's outer ring of a GeoJSON object, as (lon, lat) pairs."""
    if not isinstance(document, dict):
        raise ValueError("GeoJSON must be an object")
    kind = document.get("type")
    if kind == "FeatureCollection":
        for feature in document.get("features") or []:
            yield from _outer_rings(feature)
    elif kind == "Feature":
        yield from _outer_rings(document.get("geometry"))
    elif kind == "Polygon":
        yield _ring(document.get("coordinates"))
    elif kind == "MultiPolygon":
        for polygon in document.get("coordinates") or []:
            yield _ring(polygon)
    else:
        raise ValueError(f"GeoJSON type {kind!r} is not a Polygon or MultiPolygon")


def _ring(coordinates: Any) -> list[tuple[float, float]]:
    if not isinstance(coordinates, list) or not coordinates:
        raise ValueError("a GeoJSON Polygon needs its coordinates, a list of rings")
    ring = coordinates[0]
    if not isinstance(ring, list):
        raise ValueError("a GeoJSON ring must be a list of [lon, lat] positions")
    points = []
    for position in ring:
        if not (isinstance(position, list) and len(position) >= 2):
            raise ValueError(f"GeoJSON position {position!r:.40} is not [lon, lat]")
        lon, lat = float(position[0]), float(position[1])
        if not (-180 <= lon <= 180 and -90 <= lat <= 90):
            raise ValueError(f"GeoJSON position {position!r:.40} is not a WGS84 [lon, lat]")
        points.append((lon, lat))
    return points


def _clean(polygon: Polygon) -> Polygon:
    if len(polygon) > 1 and polygon[0] == polygon[-1]:
        return polygon[:-1]
    return polygon


def no_go_polygons(
    zones: list[ZoneConfig], workspace: Workspace, frame: GeoFrame | None
) -> tuple[Polygon, ...]:
    """The config's zones as polygons in workspace units, checked.

    Raises:
        ValueError: naming the zone: unreadable, fewer than 3 vertices, a vertex outside the
            workspace (to 1e-6 units) or not finite, (nearly) no area, or crossing itself.
    """
    out: list[Polygon] = []
    for index, zone in enumerate(zones):
        name = zone.name(index)
        try:
            polygons = zone.polygons(workspace, frame)
        except ValueError as err:
            raise ValueError(f"{name}: {err}") from None
        for polygon in map(_clean, polygons):
            if len(polygon) < 3:
                raise ValueError(f"{name}: a polygon needs at least 3 vertices")
            for point in polygon:
                if not all(math.isfinite(v) for v in point) or not workspace.contains(
                    point, margin=1e-6
                ):
                    raise ValueError(
                        f"{name}: vertex ({point[0]:.6g}, {point[1]:.6g}) units lies outside "
                        "the workspace"
                    )
            if abs(polygon_area(polygon)) < MIN_ZONE_AREA:
                raise ValueError(f"{name}: the polygon has (nearly) no area")
            crossing = polygon_crossing(polygon)
            if crossing is not None:
                raise ValueError(f"{name}: the polygon crosses itself (edges {crossing})")
            out.append(polygon)
    return tuple(out)
