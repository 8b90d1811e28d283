"""The survey that starts every episode: a full yaw turn at the survey altitude, the
camera pitch perturbed a few degrees around the scene's survey pitch (paper, Sec. V)."""

from __future__ import annotations

import numpy as np

from activescout.maps.scene import SceneParams

PITCH_JITTER_DEG = 5.0


def survey_poses(
    position_m: np.ndarray, scene: SceneParams, n_images: int, rng: np.random.Generator
) -> np.ndarray:
    """(n_images, 5) poses turning 360 deg at ``position_m``."""
    yaw_deg = np.linspace(-180.0, 180.0, n_images, endpoint=False)
    pitch_deg = scene.survey_pitch_deg + rng.uniform(-PITCH_JITTER_DEG, PITCH_JITTER_DEG, n_images)
    position = np.broadcast_to(np.asarray(position_m, dtype=float), (n_images, 3))
    return np.column_stack([position, yaw_deg, np.clip(pitch_deg, -90.0, 0.0)])


def free_position_near(
    free_space, position_m: np.ndarray, step_m: float = 10.0, max_radius_m: float = 500.0
) -> np.ndarray:
    """The given position if it is free, else the nearest free point on rings around it at
    the same altitude (the bundled Philadelphia origin is City Hall's tower)."""
    position_m = np.asarray(position_m, dtype=float)
    if free_space.is_free(position_m[None])[0]:
        return position_m
    angles = np.deg2rad(np.arange(0.0, 360.0, 15.0))
    for radius in np.arange(step_m, max_radius_m + step_m, step_m):
        ring = position_m + radius * np.column_stack(
            [np.cos(angles), np.sin(angles), np.zeros_like(angles)]
        )
        free = free_space.is_free(ring)
        if free.any():
            return ring[np.argmax(free)]
    raise ValueError(f"no free position within {max_radius_m} m of {position_m.tolist()}")
