"""The survey that starts every episode (:data:`SURVEYS`):

* ``turn``: a full yaw turn at the survey altitude, the camera pitch perturbed a few
  degrees around the scene's survey pitch (paper, Sec. V);
* ``reference`` (the reference code's ``agents.py: survey_traj``): a climb from the
  scene's start altitude to the survey altitude with the yaw spinning a full turn and the
  pitch ramping from 0 to the survey pitch, then a turn of :data:`REFERENCE_TURN_VIEWS`
  views at the survey pitch +- 10 deg (the last exactly at it)."""

from __future__ import annotations

import numpy as np

from activescout.maps.scene import SceneParams

PITCH_JITTER_DEG = 5.0
SURVEYS = ("turn", "reference")
REFERENCE_TURN_VIEWS = 11
REFERENCE_PITCH_JITTER_DEG = 10.0


def survey_poses(
    position_m: np.ndarray, scene: SceneParams, n_images: int, rng: np.random.Generator
) -> np.ndarray:
    """(n_images, 5) poses turning 360 deg at ``position_m``."""
    yaw_deg = np.linspace(-180.0, 180.0, n_images, endpoint=False)
    pitch_deg = scene.survey_pitch_deg + rng.uniform(-PITCH_JITTER_DEG, PITCH_JITTER_DEG, n_images)
    position = np.broadcast_to(np.asarray(position_m, dtype=float), (n_images, 3))
    return np.column_stack([position, yaw_deg, np.clip(pitch_deg, -90.0, 0.0)])


def reference_survey_poses(position_m: np.ndarray, scene: SceneParams, n_images: int,
                           rng: np.random.Generator, free_space) -> np.ndarray:
    """(n_images, 5) the reference survey at the (x, y) of ``position_m``: the climb
    from ``scene.start_m``'s altitude (raised to the lowest free one there, above a
    rooftop) to ``position_m``'s, then the turn at the survey pitch."""
    n_turn = min(REFERENCE_TURN_VIEWS, n_images)
    n_climb = n_images - n_turn
    x, y, top_m = (float(v) for v in position_m)
    column = np.column_stack([np.full(64, x), np.full(64, y),
                              np.linspace(min(scene.start_m[2], top_m), top_m, 64)])
    low_m = column[np.argmax(free_space.is_free(column)), 2]
    ramp = np.linspace(0.0, 1.0, n_climb)
    climb = np.column_stack([np.full(n_climb, x), np.full(n_climb, y),
                             low_m + (top_m - low_m) * ramp, _wrap_deg(360.0 * ramp),
                             scene.survey_pitch_deg * ramp])
    pitch = scene.survey_pitch_deg + rng.uniform(-REFERENCE_PITCH_JITTER_DEG,
                                                 REFERENCE_PITCH_JITTER_DEG, n_turn)
    pitch[-1] = scene.survey_pitch_deg
    turn = np.column_stack([np.full(n_turn, x), np.full(n_turn, y), np.full(n_turn, top_m),
                            _wrap_deg(np.linspace(0.0, 360.0, n_turn)),
                            np.clip(pitch, -90.0, 0.0)])
    return np.vstack([climb, turn])


def _wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0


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
