"""A top-down picture of a built map: footprints shaded by height, the filter grid's
bounds, counts in the title and the OSM attribution, so a user sees at a glance that
the city is right."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.path import Path as MplPath
from shapely.geometry import Polygon

from activescout.maps.city import CityMap
from activescout.maps.scene import SceneParams


def _polygon_path(polygon: Polygon) -> MplPath:
    """One compound path per footprint, holes included (even-odd filling cuts them out)."""
    rings = [np.asarray(polygon.exterior.coords)[:, :2]]
    rings += [np.asarray(r.coords)[:, :2] for r in polygon.interiors]
    vertices = np.concatenate(rings)
    codes = np.concatenate([
        np.r_[MplPath.MOVETO, np.full(len(r) - 2, MplPath.LINETO), MplPath.CLOSEPOLY]
        for r in rings
    ]).astype(MplPath.code_type)
    return MplPath(vertices, codes)


def render_preview(city: CityMap, path: Path, dpi: int = 110) -> Path:
    """Write the picture to ``path`` (PNG). Uses matplotlib's Agg canvas directly, so no
    display and no global pyplot state are involved."""
    scene = city.scene
    fig = Figure(figsize=(9, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    heights = np.array([b.height_m for b in city.buildings])
    # draw low buildings first so towers are on top where footprints overlap
    order = np.argsort(heights)
    paths = [_polygon_path(city.buildings[i].footprint) for i in order]
    collection = PathCollection(paths, cmap="viridis", edgecolors="black", linewidths=0.15)
    collection.set_array(heights[order])
    collection.set_clim(0.0, max(float(heights.max()), 1.0))
    ax.add_collection(collection)
    fig.colorbar(collection, ax=ax, label="building height (m)", shrink=0.8)
    (x0, x1), (y0, y1) = scene.grid_x_m, scene.grid_y_m
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="red", lw=1.2,
                           ls="--", label=f"filter grid {scene.grid_cells[0]} x "
                                          f"{scene.grid_cells[1]} cells"))
    ax.plot([0.0], [0.0], marker="+", color="red", ms=10, ls="", label="origin")
    ax.legend(loc="upper right", fontsize=8)
    bx0, by0, bx1, by1 = _bounds(city, scene)
    ax.set_xlim(bx0, bx1)
    ax.set_ylim(by0, by1)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    meta = city.metadata
    ax.set_title(
        f"{scene.title or scene.name}: {len(city.buildings)} buildings, tallest "
        f"{heights.max():.0f} m\nheights tagged {meta.get('heights_tagged', '?')}, from levels "
        f"{meta.get('heights_from_levels', '?')}, defaulted {meta.get('heights_defaulted', '?')}",
        fontsize=10,
    )
    fig.text(0.01, 0.005, "Map data (c) OpenStreetMap contributors, ODbL 1.0", fontsize=7,
             color="0.3")
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path


def _bounds(city: CityMap, scene: SceneParams) -> tuple[float, float, float, float]:
    bx0, by0, bx1, by1 = shapely.total_bounds([b.footprint for b in city.buildings])
    (x0, x1), (y0, y1) = scene.grid_x_m, scene.grid_y_m
    pad = 0.03 * max(x1 - x0, y1 - y0)
    return min(bx0, x0) - pad, min(by0, y0) - pad, max(bx1, x1) + pad, max(by1, y1) + pad
