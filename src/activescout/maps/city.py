"""`CityMap`: the scene the scout flies in, built from building footprints.

Every source of buildings (a bundled or local OSM file, an Overpass download, a
synthetic test scene) ends in :func:`build_city`, which extrudes the footprints into
one coloured mesh, rasterises a height field for free-space tests, and lays out the
filter grid and the ground graph. :func:`save_city` / :func:`load_city_dir` cache the
result on disk so that loading takes well under a second.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
import shapely
import trimesh
from shapely.geometry import Polygon

from activescout.maps.grid import FilterGrid, ground_graph
from activescout.maps.mesh import city_mesh
from activescout.maps.scene import SceneParams

#: Version of the on-disk cache: bump it whenever what a build writes changes (layout
#: or content), so older caches are not read as if current. A bundled scene's cache of
#: another version is rebuilt on load; a fetched map's is refused with the fix.
#: 2: remainder slivers dropped from the mesh (a cache built before read as version 1
#: and gave other images, so NeRF runs differed between old and fresh checkouts).
CACHE_VERSION = 2
HEIGHT_RASTER_M = 2.0  # resolution of the free-space height field
ATTRIBUTION = (
    "Map data (c) OpenStreetMap contributors, available under the Open Database License "
    "(ODbL 1.0), https://www.openstreetmap.org/copyright"
)


@dataclass(frozen=True)
class Building:
    """One extruded prism: a footprint (metres, may have holes) from min_height to height."""

    footprint: Polygon
    height_m: float
    min_height_m: float = 0.0
    osm_id: str = ""
    height_source: str = "default"  # "height", "levels" or "default"


@dataclass
class HeightField:
    """Top of the buildings on a regular raster: a point is inside a building iff its z is
    below the raster value at its xy (overhangs from ``min_height`` count as solid, which
    is the conservative choice for a flying scout)."""

    origin_m: tuple[float, float]
    resolution_m: float
    top_m: np.ndarray  # (rows along y, cols along x)

    def top_at(self, xy_m: np.ndarray) -> np.ndarray:
        xy_m = np.asarray(xy_m, dtype=np.float64)
        col = np.floor((xy_m[..., 0] - self.origin_m[0]) / self.resolution_m).astype(int)
        row = np.floor((xy_m[..., 1] - self.origin_m[1]) / self.resolution_m).astype(int)
        rows, cols = self.top_m.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        out = np.zeros(xy_m.shape[:-1])
        out[inside] = self.top_m[row[inside], col[inside]]
        return out


@dataclass
class CityMap:
    scene: SceneParams
    buildings: list[Building]
    mesh: trimesh.Trimesh
    grid: FilterGrid
    graph: sp.csr_matrix
    heights: HeightField
    metadata: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.scene.name

    @cached_property
    def walkable(self) -> np.ndarray:
        """(N,) bool over the grid's cells: the free cells of the ground graph's largest
        connected component, where targets stand and walk (a courtyard sealed off by
        buildings is free, and no place a target can walk to)."""
        _, labels = csgraph.connected_components(self.graph, directed=False)
        free = self.grid.free
        counts = np.bincount(labels[free], minlength=labels.max() + 1)
        return free & (labels == counts.argmax())

    @property
    def bounds_m(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the mesh (ground plane included)."""
        return self.mesh.bounds

    def inside_building(self, points_m: np.ndarray) -> np.ndarray:
        points_m = np.asarray(points_m, dtype=np.float64)
        return points_m[..., 2] < self.heights.top_at(points_m[..., :2])

    def is_free(self, points_m: np.ndarray, clearance_m: float = 0.0) -> np.ndarray:
        """True where a scout may be: above ground, below the altitude cap, outside buildings
        by at least ``clearance_m`` vertically."""
        points_m = np.asarray(points_m, dtype=np.float64)
        z = points_m[..., 2]
        top = self.heights.top_at(points_m[..., :2])
        return (z >= clearance_m) & (z <= self.scene.altitude_cap_m) & (z >= top + clearance_m)

    def segment_free(
        self, start_m: np.ndarray, end_m: np.ndarray, step_m: float = 1.0, clearance_m: float = 0.0
    ) -> np.ndarray:
        """True for each segment (start (..., 3) -> end (..., 3)) whose samples, ``step_m``
        apart, are all free."""
        start_m, end_m = np.broadcast_arrays(np.asarray(start_m, float), np.asarray(end_m, float))
        longest = float(np.max(np.linalg.norm(end_m - start_m, axis=-1), initial=0.0))
        t = np.linspace(0.0, 1.0, max(2, int(np.ceil(longest / step_m)) + 1))
        samples = start_m[..., None, :] + t[:, None] * (end_m - start_m)[..., None, :]
        return np.all(self.is_free(samples, clearance_m), axis=-1)


def build_city(
    scene: SceneParams, buildings: list[Building], metadata: dict | None = None, seed: int = 0
) -> CityMap:
    """Turn footprints into the full scene: mesh, height field, grid and ground graph."""
    if not buildings:
        raise ValueError(f"map {scene.name!r} has no buildings; choose an area with buildings")
    footprints = np.array([b.footprint for b in buildings], dtype=object)
    grid = _filter_grid(scene, footprints)
    mesh = city_mesh(buildings, ground_bounds_m=_ground_bounds(scene, footprints), seed=seed)
    heights = _height_field(buildings, footprints, mesh.bounds)
    meta = {
        "name": scene.name,
        "cache_version": CACHE_VERSION,
        "attribution": ATTRIBUTION,
        "origin_lat": scene.origin_lat,
        "origin_lon": scene.origin_lon,
        "bounds_m": mesh.bounds.tolist(),
        "buildings": len(buildings),
        "tallest_m": float(max(b.height_m for b in buildings)),
        "grid_cells": grid.n_cells,
        "grid_free_cells": int(grid.free.sum()),
        "triangles": len(mesh.faces),
        **(metadata or {}),
    }
    return CityMap(scene, list(buildings), mesh, grid, ground_graph(grid), heights, meta)


def _filter_grid(scene: SceneParams, footprints: np.ndarray) -> FilterGrid:
    nx, ny = scene.grid_cells
    grid = FilterGrid(scene.grid_x_m, scene.grid_y_m, (ny, nx), np.zeros(nx * ny, dtype=bool))
    inside = _points_in_any(grid.centres_m, footprints)
    return FilterGrid(scene.grid_x_m, scene.grid_y_m, (ny, nx), inside)


def _points_in_any(xy_m: np.ndarray, footprints: np.ndarray) -> np.ndarray:
    tree = shapely.STRtree(footprints)
    point_idx, _ = tree.query(shapely.points(xy_m), predicate="within")
    inside = np.zeros(len(xy_m), dtype=bool)
    inside[point_idx] = True
    return inside


def _ground_bounds(scene: SceneParams, footprints: np.ndarray) -> tuple[float, float, float, float]:
    """The ground plane covers the buildings and the grid, with a margin so that views
    towards the edge still see ground rather than a void."""
    bx0, by0, bx1, by1 = shapely.total_bounds(footprints)
    margin = 100.0
    return (
        min(bx0, scene.grid_x_m[0]) - margin,
        min(by0, scene.grid_y_m[0]) - margin,
        max(bx1, scene.grid_x_m[1]) + margin,
        max(by1, scene.grid_y_m[1]) + margin,
    )


def _height_field(
    buildings: list[Building], footprints: np.ndarray, mesh_bounds: np.ndarray
) -> HeightField:
    res = HEIGHT_RASTER_M
    x0, y0 = mesh_bounds[0, :2]
    cols = int(np.ceil((mesh_bounds[1, 0] - x0) / res))
    rows = int(np.ceil((mesh_bounds[1, 1] - y0) / res))
    top = np.zeros((rows, cols))
    # one small window per building (its bounding box) instead of one point object per
    # raster cell: shapely.contains_xy tests raw coordinates against the prepared footprint
    bounds = shapely.bounds(footprints)
    c0 = np.clip(np.floor((bounds[:, 0] - x0) / res - 0.5).astype(int), 0, cols)
    c1 = np.clip(np.ceil((bounds[:, 2] - x0) / res + 0.5).astype(int), 0, cols)
    r0 = np.clip(np.floor((bounds[:, 1] - y0) / res - 0.5).astype(int), 0, rows)
    r1 = np.clip(np.ceil((bounds[:, 3] - y0) / res + 0.5).astype(int), 0, rows)
    shapely.prepare(footprints)
    for i, building in enumerate(buildings):
        xs = x0 + (np.arange(c0[i], c1[i]) + 0.5) * res
        ys = y0 + (np.arange(r0[i], r1[i]) + 0.5) * res
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        inside = shapely.contains_xy(footprints[i], gx, gy)
        window = top[r0[i]:r1[i], c0[i]:c1[i]]
        np.maximum(window, np.where(inside, building.height_m, 0.0), out=window)
    return HeightField((float(x0), float(y0)), res, top)


# --- cache on disk -----------------------------------------------------------------------

MESH_FILE, ARRAYS_FILE, META_FILE = "city.ply", "city.npz", "meta.json"


def save_city(city: CityMap, folder: Path, extra_files: dict[str, Path] | None = None) -> Path:
    """Write the city into ``folder`` atomically: everything goes into a temporary sibling
    that is renamed at the end, so an error or Ctrl-C never leaves a half-built map."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; a map folder is not
        city.mesh.export(tmp / MESH_FILE)
        np.savez_compressed(tmp / ARRAYS_FILE, **_city_arrays(city))
        meta = {**city.metadata, "scene": city.scene.to_dict()}
        (tmp / META_FILE).write_text(json.dumps(meta, indent=2))
        for name, src in (extra_files or {}).items():
            shutil.copy2(src, tmp / name)
        if folder.exists():
            # move the old map aside first, so readers see it missing only between two renames
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.old.", dir=folder.parent))
            os.replace(folder, old / folder.name)
            os.replace(tmp, folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def _city_arrays(city: CityMap) -> dict[str, np.ndarray]:
    b = city.buildings
    coo = city.graph.tocoo()
    return {
        "footprints_wkb": np.array(shapely.to_wkb([x.footprint for x in b]), dtype=object),
        "height_m": np.array([x.height_m for x in b]),
        "min_height_m": np.array([x.min_height_m for x in b]),
        "osm_id": np.array([x.osm_id for x in b]),
        "height_source": np.array([x.height_source for x in b]),
        "inside_building": city.grid.inside_building,
        "graph_rows": coo.row.astype(np.int32),
        "graph_cols": coo.col.astype(np.int32),
        "graph_m": coo.data,
        "height_top_m": city.heights.top_m.astype(np.float32),
        "height_origin_m": np.array(city.heights.origin_m),
        "height_res_m": np.array(city.heights.resolution_m),
    }


def cache_is_current(folder: Path) -> bool:
    """Whether ``folder`` holds a cache this version of activescout reads."""
    meta = json.loads((Path(folder) / META_FILE).read_text())
    return meta.get("cache_version") == CACHE_VERSION


def load_city_dir(folder: Path) -> CityMap:
    """Load a city cached by :func:`save_city`."""
    folder = Path(folder)
    meta = json.loads((folder / META_FILE).read_text())
    if meta.get("cache_version") != CACHE_VERSION:
        raise ValueError(
            f"map cache {folder} has version {meta.get('cache_version')}, this activescout reads "
            f"{CACHE_VERSION}; rebuild it with `activescout fetch-map {folder.name} --force`"
        )
    scene = SceneParams.from_dict(meta.pop("scene"))
    arrays = np.load(folder / ARRAYS_FILE, allow_pickle=True)
    footprints = shapely.from_wkb(arrays["footprints_wkb"])
    buildings = [
        Building(fp, float(h), float(mh), str(i), str(s))
        for fp, h, mh, i, s in zip(
            footprints,
            arrays["height_m"],
            arrays["min_height_m"],
            arrays["osm_id"],
            arrays["height_source"],
            strict=True,
        )
    ]
    nx, ny = scene.grid_cells
    grid = FilterGrid(scene.grid_x_m, scene.grid_y_m, (ny, nx), arrays["inside_building"])
    n = grid.n_cells
    graph = sp.csr_matrix(
        (arrays["graph_m"], (arrays["graph_rows"], arrays["graph_cols"])), shape=(n, n)
    )
    heights = HeightField(
        tuple(arrays["height_origin_m"]),
        float(arrays["height_res_m"]),
        arrays["height_top_m"].astype(np.float64),
    )
    mesh = trimesh.load(folder / MESH_FILE, process=False, force="mesh")
    return CityMap(scene, buildings, mesh, grid, graph, heights, meta)
