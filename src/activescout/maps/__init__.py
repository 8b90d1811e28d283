"""Maps: OpenStreetMap data -> `CityMap` (footprints, mesh, filter grid, ground graph).

`load_city(name)` is the one call the rest of the project makes.
"""

from activescout.maps.city import Building, CityMap, build_city, load_city_dir, save_city
from activescout.maps.grid import FilterGrid
from activescout.maps.scene import SceneParams
from activescout.maps.store import available_maps, bundled_scenes, load_city, maps_dir

__all__ = [
    "Building",
    "CityMap",
    "FilterGrid",
    "SceneParams",
    "available_maps",
    "build_city",
    "bundled_scenes",
    "load_city",
    "load_city_dir",
    "maps_dir",
    "save_city",
]
