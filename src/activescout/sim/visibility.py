"""Which points a view sees: project, keep those in the image, compare with a depth image.

A point is visible from a pose when it projects inside the image, in front of the
camera, and its z-depth is at most the rendered occluder depth at its pixel plus a
tolerance; a pixel with no surface (:data:`SKY_DEPTH_M`) hides nothing. The depth is
sampled at the pixel the point falls in (nearest pixel centre), so errors are confined
to points within half a pixel of an occluder's silhouette.
"""

from __future__ import annotations

import numpy as np

from activescout.camera import SKY_DEPTH_M, Intrinsics, project_points, unproject_points

#: Default slack of the depth comparison (metres). A cell centre floats in the air, so it
#: is never its own occluder; the slack only absorbs depth-buffer quantisation (24 bit,
#: near plane 0.5 m: 0.12 m at 1 km). Larger values count points just inside a low
#: building as seen (the per-cell ray casts agree best at 0-0.5 m).
DEFAULT_TOLERANCE_M = 0.5


#: Fewest pixels of a target that make a detection (:meth:`World.detect`).
MIN_TARGET_PIXELS = 4


def detection_range_m(
    intrinsics: Intrinsics, target_size_m: float, min_pixels: int = MIN_TARGET_PIXELS
) -> float:
    """Farthest distance at which a target can cover ``min_pixels`` pixels: a face of
    side s at range r spans about (f s / r)^2 pixels. Beyond it a cell in plain view is
    still not *seen* for tracking, because a target standing there cannot be detected;
    counting it as seen would let the filters drain mass from where targets can be."""
    return float(intrinsics.focal_px * target_size_m / np.sqrt(min_pixels))


def within_range(points_m: np.ndarray, position_m: np.ndarray, range_m: float) -> np.ndarray:
    """(P,) bool: points no farther than ``range_m`` from ``position_m``."""
    return np.linalg.norm(np.asarray(points_m) - np.asarray(position_m)[:3], axis=-1) <= range_m


def in_view(
    points_m: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For one pose: ``(mask, row, col, zdepth_m)``; mask is (P,) over points, and row,
    col, zdepth_m are given for the masked points only."""
    u, v, z = project_points(points_m, pose, intrinsics)
    with np.errstate(invalid="ignore"):
        mask = (z > 0) & (u >= 0) & (u < intrinsics.width_px) & (v >= 0)
        mask &= v < intrinsics.height_px
    return mask, v[mask].astype(np.intp), u[mask].astype(np.intp), z[mask]


def sprite_points(
    points_m: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics, size_px: int
) -> np.ndarray:
    """(P, size_px**2, 3): for each point, the world points its ``size_px`` square point
    sprite stands for, one per pixel the sprite covers, at the point's own z-depth.

    OpenGL draws a point of size s over the pixels whose centres lie in
    [u - s/2, u + s/2) x [v - s/2, v + s/2), every fragment at the point's depth; a
    fragment survives the depth test when nothing is nearer along its pixel's ray, which
    is the line-of-sight test of the world point returned here. Points behind the camera
    give points behind it too (no fragment of them is drawn)."""
    u, v, z = project_points(points_m, pose, intrinsics)
    offsets = np.arange(int(size_px)) + 0.5

    def centres(c):  # (P, s): the centres of the covered pixels along one axis
        return np.ceil(c - size_px / 2.0 - 0.5)[:, None] + offsets

    columns, rows = centres(u)[:, None, :], centres(v)[:, :, None]  # (P, 1, s), (P, s, 1)
    points = unproject_points(columns, rows, z[:, None, None], pose, intrinsics)
    return points.reshape(len(u), -1, 3)


def visible_in_depth(
    depth_m: np.ndarray,
    pose: np.ndarray,
    intrinsics: Intrinsics,
    points_m: np.ndarray,
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> np.ndarray:
    """(P,) bool: points (P, 3) seen in the (H, W) z-depth image ``depth_m`` of ``pose``."""
    if depth_m.shape != (intrinsics.height_px, intrinsics.width_px):
        raise ValueError(
            f"depth image {depth_m.shape} does not match intrinsics "
            f"{intrinsics.height_px} x {intrinsics.width_px}"
        )
    mask, row, col, z = in_view(points_m, pose, intrinsics)
    surface = depth_m[row, col]
    seen = (surface == SKY_DEPTH_M) | (z <= surface + tolerance_m)
    visible = np.zeros(len(points_m), dtype=bool)
    visible[np.flatnonzero(mask)[seen]] = True
    return visible
