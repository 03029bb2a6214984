"""`[[zones]]` in the config: workspace units, metres or GeoJSON -> CoreSettings.no_go_zones."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from swarmd.config import ConfigError, parse_config
from swarmd.geodesy import workspace_from_corners

BASE = {"swarm": "s1", "agent": "r1"}
SW_LAT, SW_LON, NE_LAT, NE_LON = 47.0, 8.0, 47.0003, 8.00044  # about 33 m x 33 m
GEO = {"sw_lat": SW_LAT, "sw_lon": SW_LON, "ne_lat": NE_LAT, "ne_lon": NE_LON}


def config(zones: list[dict[str, Any]], workspace: dict[str, Any] | None = None) -> Any:
    data: dict[str, Any] = {**BASE, "zones": zones}
    if workspace is not None:
        data["workspace"] = workspace
    return parse_config(data, environ={})


def test_units_and_metres_zones_become_polygons_in_units() -> None:
    got = config(
        [
            {"id": "a", "polygon": [[0.2, 0.2], [0.4, 0.2], [0.3, 0.4]]},
            {"polygon_m": [[4.0, 4.0], [8.0, 4.0], [8.0, 8.0], [4.0, 8.0], [4.0, 4.0]]},
        ],
        {"width_m": 40.0, "height_m": 20.0},
    ).no_go_zones()
    assert got[0] == ((0.2, 0.2), (0.4, 0.2), (0.3, 0.4))
    assert got[1] == ((0.1, 0.1), (0.2, 0.1), (0.2, 0.2), (0.1, 0.2))  # closing vertex dropped


def test_geojson_inline_and_from_a_file(tmp_path: Path) -> None:
    frame, workspace = workspace_from_corners(SW_LAT, SW_LON, NE_LAT, NE_LON)
    ring = [[8.0001, 47.0001], [8.0002, 47.0001], [8.0002, 47.0002], [8.0001, 47.0001]]
    polygon = {"type": "Polygon", "coordinates": [ring]}
    path = tmp_path / "zones.geojson"
    collection = {
        "type": "FeatureCollection",
        "features": [{"type": "Feature", "geometry": polygon, "properties": {}}] * 2,
    }
    path.write_text(json.dumps(collection))
    got = config([{"geojson": json.dumps(polygon)}, {"geojson_file": str(path)}], GEO).no_go_zones()
    assert len(got) == 3 and got[0] == got[1] == got[2] and len(got[0]) == 3
    expected = workspace.to_units(frame.to_en(47.0001, 8.0001))
    assert got[0][0] == pytest.approx(expected, abs=1e-12)
    assert all(workspace.contains(p) for p in got[0])


@pytest.mark.parametrize(
    ("zones", "workspace", "message"),
    [
        ([{"polygon": [[0.2, 0.2], [0.4, 0.2]]}], None, "zones.0.polygon"),
        ([{}], None, "exactly one of polygon, polygon_m, geojson, geojson_file; got none"),
        ([{"polygon": [[0.2, 0.2], [1.4, 0.2], [0.3, 0.4]]}], None, "lies outside the workspace"),
        ([{"polygon": [[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]]}], None, "no area"),
        ([{"geojson": '{"type": "Polygon", "coordinates": [[[8, 47], [8, 47], [8, 47]]]}'}],
         None, "need the workspace on the globe"),
        ([{"geojson": '{"type": "Point", "coordinates": [8, 47]}'}], GEO, "not a Polygon"),
        ([{"geojson": "{not json"}], GEO, "geojson is not JSON"),
        ([{"geojson_file": "/nonexistent/z.geojson"}], GEO, "cannot read"),
        ([{"polygon": [[0.2, 0.2], [0.4, 0.2], [0.3, 0.4]]}] * 33, None,
         "zones: List should have at most 32 items"),
        ([{"polygon": [[0.5 + 0.3 * math.cos(a / 40), 0.5 + 0.3 * math.sin(a / 40)]
                       for a in range(0, 251, 4)]}] * 9,
         None, "vertices in all, at most 512"),
    ],
)  # fmt: skip
def test_bad_zones_are_one_line_naming_the_zone(
    zones: list[dict[str, Any]], workspace: dict[str, Any] | None, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        config(zones, workspace)
    assert message in str(info.value) and "\n" not in str(info.value)
