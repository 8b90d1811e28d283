"""Maps: OpenStreetMap data -> `CityMap` (footprints, mesh, filter grid, ground graph).

`load_city(name)` is the one call the rest of the project makes. The names below load
their module on first use, so that importing a light part (`maps.scene`, `maps.grid`)
does not import trimesh with `maps.city`.
"""

from activescout._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(globals(), {
    "city": ["Building", "CityMap", "build_city", "load_city_dir", "save_city"],
    "grid": ["FilterGrid"],
    "scene": ["SceneParams"],
    "store": ["available_maps", "bundled_scenes", "load_city", "maps_dir"],
})
