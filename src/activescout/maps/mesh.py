"""Extrude building footprints into one coloured triangle mesh with a tiled ground plane.

Colours matter beyond looks: the NeRF learns the city from these images, so every
building gets its own facade colour, roofs a darker tone of it, and the ground is laid
in tiles of slightly different greys, giving texture to learn from and to localise by.
Faces do not share vertices, so renders are flat-shaded and walls differ from roofs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import trimesh
from shapely.geometry.polygon import orient

if TYPE_CHECKING:
    from activescout.maps.city import Building

GROUND_TILE_M = 40.0
MIN_PRISM_M = 0.5  # thinnest prism extruded (a part whose top is at its bottom)
ROOF_SHADE, ROOF_NORMAL_Z = 0.7, 0.7  # faces whose normal points up this much are roofs
# Muted facade colours (RGB 0-255): brick, sandstone, concrete, glass, limestone, slate.
FACADE_PALETTE = np.array(
    [
        [166, 84, 64],
        [196, 170, 120],
        [150, 150, 150],
        [96, 130, 160],
        [210, 200, 180],
        [110, 110, 125],
        [180, 120, 90],
        [140, 160, 130],
    ],
    dtype=float,
)


def extrude(building: Building) -> trimesh.Trimesh:
    """A closed prism from ``min_height_m`` to ``height_m`` (roof and floor capped)."""
    triangles = prism_triangles(building)
    n = len(triangles)
    return trimesh.Trimesh(triangles.reshape(-1, 3), np.arange(3 * n).reshape(n, 3))


def prism_triangles(building: Building) -> np.ndarray:
    """(T, 3, 3) triangles of the prism, wound so normals face out: roof and floor from an
    earcut triangulation of the footprint (holes kept), and two triangles per ring edge for
    the walls. Built with numpy rather than through trimesh's extrude_polygon, which
    spends most of its time making and processing a mesh object per building."""
    footprint = orient(building.footprint, 1.0)  # exterior counter-clockwise, holes clockwise
    z0 = building.min_height_m
    z1 = z0 + max(building.height_m - building.min_height_m, MIN_PRISM_M)
    try:
        vertices, faces = trimesh.creation.triangulate_polygon(footprint, engine="earcut")
    except (ValueError, RuntimeError, IndexError):
        # a footprint earcut cannot cut (rare, after repair): its convex hull keeps it solid
        footprint = orient(footprint.convex_hull, 1.0)
        vertices, faces = trimesh.creation.triangulate_polygon(footprint, engine="earcut")
    cap = vertices[faces]  # (F, 3, 2)
    e1, e2 = cap[:, 1] - cap[:, 0], cap[:, 2] - cap[:, 0]
    clockwise = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    cap[clockwise] = cap[clockwise, ::-1]
    roof = np.concatenate([cap, np.full((*cap.shape[:2], 1), z1)], axis=-1)
    floor = np.concatenate([cap[:, ::-1], np.full((*cap.shape[:2], 1), z0)], axis=-1)
    rings = [np.asarray(footprint.exterior.coords)[:, :2]]
    rings += [np.asarray(r.coords)[:, :2] for r in footprint.interiors]
    a = np.concatenate([r[:-1] for r in rings])
    b = np.concatenate([r[1:] for r in rings])
    a0, b0 = np.c_[a, np.full(len(a), z0)], np.c_[b, np.full(len(b), z0)]
    a1, b1 = np.c_[a, np.full(len(a), z1)], np.c_[b, np.full(len(b), z1)]
    walls = np.concatenate([np.stack([a0, b0, b1], 1), np.stack([a0, b1, a1], 1)])
    return np.concatenate([roof, floor, walls])


def building_colours(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) facade colours: a palette entry per building, jittered so neighbours differ."""
    rng = np.random.default_rng(seed)
    base = FACADE_PALETTE[rng.integers(len(FACADE_PALETTE), size=n)]
    return np.clip(base * rng.uniform(0.8, 1.15, size=(n, 1)), 0, 255)


def city_mesh(
    buildings: list[Building], ground_bounds_m: tuple[float, float, float, float], seed: int = 0
) -> trimesh.Trimesh:
    prisms = [prism_triangles(b) for b in buildings]
    colours = building_colours(len(prisms), seed)
    triangles = np.concatenate(prisms)
    face_rgb = np.repeat(colours, [len(p) for p in prisms], axis=0)
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normal, axis=1)
    roof = normal[:, 2] > ROOF_NORMAL_Z * np.maximum(length, 1e-12)
    face_rgb[roof] *= ROOF_SHADE  # Unshared vertices, one colour per face: darker roofs
    parts = [_with_face_colours(triangles.reshape(-1, 3), face_rgb),
             ground_tiles(ground_bounds_m, seed)]
    return trimesh.util.concatenate(parts)


def _with_face_colours(corners: np.ndarray, face_rgb: np.ndarray) -> trimesh.Trimesh:
    n_faces = len(corners) // 3
    faces = np.arange(3 * n_faces).reshape(n_faces, 3)
    rgba = np.column_stack([np.repeat(face_rgb, 3, axis=0), np.full(3 * n_faces, 255.0)])
    return trimesh.Trimesh(corners, faces, vertex_colors=rgba.astype(np.uint8), process=False)


def ground_tiles(bounds_m: tuple[float, float, float, float], seed: int = 0) -> trimesh.Trimesh:
    """A ground plane at z = 0 made of square tiles of random asphalt greys, facing up."""
    x0, y0, x1, y1 = bounds_m
    xs = np.arange(x0, x1 + GROUND_TILE_M, GROUND_TILE_M)
    ys = np.arange(y0, y1 + GROUND_TILE_M, GROUND_TILE_M)
    gx, gy = np.meshgrid(xs[:-1], ys[:-1], indexing="xy")
    ax, ay = gx.ravel(), gy.ravel()
    bx, by = ax + GROUND_TILE_M, ay + GROUND_TILE_M
    z = np.zeros_like(ax)
    a, b = np.stack([ax, ay, z], -1), np.stack([bx, ay, z], -1)
    c, d = np.stack([bx, by, z], -1), np.stack([ax, by, z], -1)
    corners = np.stack([a, b, c, a, c, d], axis=1).reshape(-1, 3)  # counter-clockwise: normal +z
    rng = np.random.default_rng(seed + 1)
    grey = rng.uniform(70, 120, size=len(ax))
    tint = np.array([1.0, 1.02, 0.97])
    tile_rgb = np.clip(grey[:, None] * tint, 0, 255)
    return _with_face_colours(corners, np.repeat(tile_rgb, 2, axis=0))
