"""The one pose and camera convention of the project.

World frame: metres, x east, y north, z up.

A scout pose for planning is 5-D: ``(x_m, y_m, z_m, yaw_deg, pitch_deg)``.

* ``yaw_deg`` is the heading of the optical axis, measured from +x towards +y
  (yaw 0 looks east, yaw 90 looks north).
* ``pitch_deg`` is the elevation of the optical axis: 0 looks at the horizon,
  -90 straight down, +90 straight up.

The camera frame follows OpenGL (and pyrender): x right, y up, and the camera
looks along its -z axis. :func:`pose_to_matrix` turns a 5-D pose into the 4x4
camera-to-world matrix in that frame; the renderer, the NeRF and the visibility
code all call it, so there is exactly one place where the convention lives.

Depth images throughout the project are **z-depth** (distance along the optical
axis, metres), and pixels that see no surface (sky) hold :data:`SKY_DEPTH_M`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Depth value of a pixel that sees nothing (sky): "no return", as a depth sensor
#: reports it and as pyrender's depth buffer does.
SKY_DEPTH_M = 0.0

#: Depth convention stored in every recording.
DEPTH_KIND = "z-depth"

POSE_FIELDS = ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg")


def pose_to_matrix(pose: np.ndarray) -> np.ndarray:
    """Camera-to-world SE(3) matrices (OpenGL camera frame) for 5-D poses.

    ``pose`` has shape (5,) or (..., 5); the result has shape (4, 4) or (..., 4, 4).
    """
    pose = np.asarray(pose, dtype=np.float64)
    yaw = np.deg2rad(pose[..., 3])
    pitch = np.deg2rad(pose[..., 4])
    forward = np.stack(
        [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1
    )
    # "right" depends on yaw alone, so looking straight down keeps a defined heading.
    right = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], axis=-1)
    up = np.cross(right, forward)
    matrix = np.zeros(pose.shape[:-1] + (4, 4))
    matrix[..., :3, 0] = right
    matrix[..., :3, 1] = up
    matrix[..., :3, 2] = -forward
    matrix[..., :3, 3] = pose[..., :3]
    matrix[..., 3, 3] = 1.0
    return matrix


def matrix_to_pose(matrix: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pose_to_matrix` (roll is assumed zero, as for every scout pose)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    forward = -matrix[..., :3, 2]
    right = matrix[..., :3, 0]
    pitch = np.arcsin(np.clip(forward[..., 2], -1.0, 1.0))
    yaw = np.arctan2(right[..., 0], -right[..., 1])
    return np.concatenate(
        [matrix[..., :3, 3], np.rad2deg(yaw)[..., None], np.rad2deg(pitch)[..., None]], axis=-1
    )


def validate_pose(pose: np.ndarray) -> np.ndarray:
    """Return ``pose`` as a float array of shape (..., 5), or raise ValueError saying why not."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape[-1:] != (5,):
        raise ValueError(
            f"a pose has 5 numbers (x, y, z, yaw_deg, pitch_deg), got shape {pose.shape}"
        )
    if not np.all(np.isfinite(pose)):
        raise ValueError("pose contains NaN or infinity; give finite x, y, z, yaw_deg, pitch_deg")
    return pose


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with square pixels, defined by its image size and horizontal FOV."""

    width_px: int = 320
    height_px: int = 320
    hfov_deg: float = 90.0

    def __post_init__(self) -> None:
        if int(self.width_px) <= 0 or int(self.height_px) <= 0:
            raise ValueError(
                f"image size must be positive, got {self.width_px} x {self.height_px} px"
            )
        if not 0.0 < float(self.hfov_deg) < 180.0:
            raise ValueError(f"horizontal FOV must be in (0, 180) deg, got {self.hfov_deg}")

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width_px / np.tan(np.deg2rad(self.hfov_deg) / 2.0)

    @property
    def cx_px(self) -> float:
        return self.width_px / 2.0

    @property
    def cy_px(self) -> float:
        return self.height_px / 2.0

    @property
    def vfov_deg(self) -> float:
        return float(np.rad2deg(2.0 * np.arctan(self.cy_px / self.focal_px)))

    def matrix(self) -> np.ndarray:
        """The 3x3 K matrix (image rows grow downwards, as in the images we store)."""
        return np.array(
            [[self.focal_px, 0.0, self.cx_px], [0.0, self.focal_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    def scaled(self, width_px: int, height_px: int | None = None) -> Intrinsics:
        """The same field of view at another resolution (used for low-res planning renders)."""
        height_px = width_px if height_px is None else height_px
        return Intrinsics(width_px, height_px, self.hfov_deg)

    def camera_directions(self) -> np.ndarray:
        """Per-pixel ray directions in the camera frame, shape (H, W, 3), with z = -1.

        Scaling a direction by a z-depth gives the camera-frame point that pixel sees.
        """
        u = np.arange(self.width_px) + 0.5
        v = np.arange(self.height_px) + 0.5
        return self.directions_at(*np.meshgrid(u, v))

    def directions_at(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """Camera-frame directions (..., 3), z = -1, through image points (u, v) of any
        shape (pixel (c, r) has its centre at (c + 0.5, r + 0.5))."""
        u_px, v_px = np.broadcast_arrays(np.asarray(u_px, dtype=np.float64), v_px)
        return np.stack([(u_px - self.cx_px) / self.focal_px,
                         -(v_px - self.cy_px) / self.focal_px,
                         -np.ones_like(u_px)], axis=-1)


def world_rays(pose: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and directions in the world frame for every pixel of a view.

    Directions are scaled so that ``origin + depth * direction`` is the world point at
    z-depth ``depth`` (they are *not* unit length). Shapes: (H, W, 3) each.
    """
    c2w = pose_to_matrix(pose)
    directions = intrinsics.camera_directions() @ c2w[:3, :3].T
    origins = np.broadcast_to(c2w[:3, 3], directions.shape)
    return origins, directions


def project_points(
    points_w: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points into a view.

    Returns ``(u_px, v_px, zdepth_m)``, each of shape points_w.shape[:-1]; points behind
    the camera have ``zdepth_m <= 0``. Pixel (u, v) lies in column floor(u), row floor(v).
    """
    c2w = pose_to_matrix(pose)
    rotation, translation = c2w[:3, :3], c2w[:3, 3]
    points_c = (np.asarray(points_w) - translation) @ rotation
    zdepth = -points_c[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.cx_px + intrinsics.focal_px * points_c[..., 0] / zdepth
        v = intrinsics.cy_px - intrinsics.focal_px * points_c[..., 1] / zdepth
    return u, v, zdepth


def unproject_points(u_px: np.ndarray, v_px: np.ndarray, zdepth_m: np.ndarray,
                     pose: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """World points (..., 3) at z-depth ``zdepth_m`` through image points (u, v): the
    inverse of :func:`project_points` (the three broadcast together)."""
    u_px, v_px, zdepth_m = np.broadcast_arrays(u_px, v_px, zdepth_m)
    c2w = pose_to_matrix(pose)
    points_c = intrinsics.directions_at(u_px, v_px) * zdepth_m[..., None]
    return points_c @ c2w[:3, :3].T + c2w[:3, 3]


def yaw_turn(pose: np.ndarray, n_yaws: int = 4) -> np.ndarray:
    """The poses of a full yaw turn at one position: ``n_yaws`` headings 360/n apart.

    ``pose`` (..., 5) -> (..., n_yaws, 5), keeping position and pitch.
    """
    pose = np.asarray(pose, dtype=np.float64)
    offsets = np.arange(n_yaws) * (360.0 / n_yaws)
    turned = np.repeat(pose[..., None, :], n_yaws, axis=-2)
    turned[..., 3] = wrap_deg(turned[..., 3] + offsets)
    return turned


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Wrap angles to [-180, 180)."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0
