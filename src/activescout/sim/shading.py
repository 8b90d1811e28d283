"""Sunlight baked into vertex colours, and the target boxes.

The city mesh is flat-shaded with unshared vertices, and a Lambertian sun plus ambient
light is independent of the viewpoint, so its shade per face can be computed once and
stored in the vertex colours; pyrender then draws with ``RenderFlags.FLAT`` (no per-pixel
lighting). The image is the one a pyrender ``DirectionalLight`` with a purely diffuse
material would give, at a fraction of the cost on a software rasteriser (320 x 320,
90k triangles on llvmpipe: 23 ms flat against 124 ms with pyrender's PBR lighting).
The sun is fixed in the world, so walls facing it are bright, walls facing away dim,
and roofs (already darker in the map's colours) differ from both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh


@dataclass(frozen=True)
class Sun:
    """A directional sun: ``azimuth_deg`` from +x towards +y (as yaw), ``elevation_deg``
    above the horizon; shade = ambient + diffuse * max(0, n . towards_sun)."""

    # A high sun from the south-south-east: roofs (drawn 0.7x darker in the map's colours)
    # come out brightest, then south, east and the shaded north / west walls, each a
    # distinct shade (factors 0.78, 0.66, 0.53, 0.35).
    azimuth_deg: float = -60.0
    elevation_deg: float = 65.0
    ambient: float = 0.35
    diffuse: float = 0.85

    @property
    def towards_sun(self) -> np.ndarray:
        az, el = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])

    def shade(self, normals: np.ndarray) -> np.ndarray:
        """Brightness factor per unit normal (..., 3) -> (...)."""
        return self.ambient + self.diffuse * np.clip(normals @ self.towards_sun, 0.0, None)


#: One fixed colour per target index (RGB, 0-255), saturated so targets stand out from
#: the muted facades; index i uses ``TARGET_COLOURS[i % len(TARGET_COLOURS)]``.
TARGET_COLOURS = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
     [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212]],
    dtype=np.uint8,
)


def sun_shaded(mesh: trimesh.Trimesh, sun: Sun) -> trimesh.Trimesh:
    """A copy of a mesh with the sun baked into its vertex colours, one shade per face
    (vertices are unshared in the copy, so every face keeps its own flat shade)."""
    return _faces(mesh, np.ones(len(mesh.faces), dtype=bool), sun.shade(mesh.face_normals))


def split_ground(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(buildings, ground): the ground is the faces lying in z = 0 facing up.

    Visibility needs buildings alone: a segment between two points above z = 0 never
    crosses the ground, so only buildings can occlude a cell centre.
    """
    corners_z = mesh.vertices[mesh.faces][:, :, 2]
    ground = np.all(np.abs(corners_z) < 1e-6, axis=1) & (mesh.face_normals[:, 2] > 0.99)
    return _faces(mesh, ~ground), _faces(mesh, ground)


def _faces(mesh: trimesh.Trimesh, keep: np.ndarray,
           face_factor: np.ndarray | None = None) -> trimesh.Trimesh:
    """The kept faces as an unshared-vertex mesh, colours scaled by ``face_factor``."""
    faces = mesh.faces[keep]
    corners = mesh.vertices[faces].reshape(-1, 3)
    rgba = np.asarray(mesh.visual.vertex_colors, dtype=np.float64)[faces]  # (F, 3, 4)
    if face_factor is not None:
        rgba[..., :3] *= face_factor[keep][:, None, None]
    rgba = np.clip(rgba.reshape(-1, 4), 0, 255).astype(np.uint8)
    return trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3),
                           vertex_colors=rgba, process=False)


def target_box(size_m: float, index: int, sun: Sun) -> trimesh.Trimesh:
    """A cube of side ``size_m`` centred at the origin in target ``index``'s colour, lit."""
    cube = trimesh.creation.box(extents=(size_m,) * 3)
    corners = cube.vertices[cube.faces].reshape(-1, 3)
    rgb = TARGET_COLOURS[index % len(TARGET_COLOURS)].astype(np.float64)
    face_rgb = rgb * sun.shade(cube.face_normals)[:, None]
    rgba = np.column_stack([np.repeat(face_rgb, 3, axis=0), np.full(len(corners), 255.0)])
    return trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3),
                           vertex_colors=np.clip(rgba, 0, 255).astype(np.uint8), process=False)
