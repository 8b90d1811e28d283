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

if TYPE_CHECKING:
    from activescout.maps.city import Building

GROUND_TILE_M = 40.0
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
    extent = max(building.height_m - building.min_height_m, 0.5)
    prism = trimesh.creation.extrude_polygon(building.footprint, extent)
    prism.apply_translation((0.0, 0.0, building.min_height_m))
    return prism


def building_colours(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) facade colours: a palette entry per building, jittered so neighbours differ."""
    rng = np.random.default_rng(seed)
    base = FACADE_PALETTE[rng.integers(len(FACADE_PALETTE), size=n)]
    return np.clip(base * rng.uniform(0.8, 1.15, size=(n, 1)), 0, 255)


def city_mesh(
    buildings: list[Building], ground_bounds_m: tuple[float, float, float, float], seed: int = 0
) -> trimesh.Trimesh:
    prisms = [extrude(b) for b in buildings]
    colours = building_colours(len(prisms), seed)
    parts = [_flat_coloured(p, c, roof_shade=0.7) for p, c in zip(prisms, colours, strict=True)]
    parts.append(ground_tiles(ground_bounds_m, seed))
    return trimesh.util.concatenate(parts)


def _flat_coloured(mesh: trimesh.Trimesh, rgb: np.ndarray, roof_shade: float) -> trimesh.Trimesh:
    """Unshared vertices, one colour per face: ``rgb`` on walls, darker on roofs."""
    face_rgb = np.tile(rgb, (len(mesh.faces), 1))
    face_rgb[mesh.face_normals[:, 2] > 0.7] *= roof_shade
    return _with_face_colours(mesh.vertices[mesh.faces].reshape(-1, 3), face_rgb)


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
