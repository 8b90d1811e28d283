"""Small synthetic cities of boxes, for tests and benchmarks that need exact geometry."""

from __future__ import annotations

from shapely.geometry import box

from activescout.maps.city import Building, CityMap, build_city
from activescout.maps.scene import SceneParams


def box_city(
    boxes: list[tuple[float, float, float, float, float]],
    extent_m: float = 200.0,
    cells: int = 40,
    altitude_cap_m: float = 120.0,
    name: str = "boxes",
) -> CityMap:
    """A city of axis-aligned boxes ``(x0, y0, x1, y1, height_m)`` on a square scene
    ``[-extent_m, extent_m]^2`` with a ``cells x cells`` filter grid."""
    scene = SceneParams(
        name=name,
        title=f"synthetic {name}",
        origin_lat=0.0,
        origin_lon=0.0,
        grid_x_m=(-extent_m, extent_m),
        grid_y_m=(-extent_m, extent_m),
        grid_cells=(cells, cells),
        altitude_cap_m=altitude_cap_m,
        waypoint_altitude_m=(altitude_cap_m / 3, altitude_cap_m),
        survey_altitude_m=altitude_cap_m,
        start_m=(0.0, 0.0, altitude_cap_m / 2),
        target_altitude_m=4.0,
    )
    buildings = [
        Building(box(x0, y0, x1, y1), float(h), osm_id=f"box{i}", height_source="height")
        for i, (x0, y0, x1, y1, h) in enumerate(boxes)
    ]
    return build_city(scene, buildings, {"source": "synthetic"})
