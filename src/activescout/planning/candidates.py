"""Candidate scout poses: waypoints in free space, each with a cloud of pose particles.

The paper scores 10 "scout distributions", each represented by 10 pose particles
around a waypoint. Poses are 5-D ``(x_m, y_m, z_m, yaw_deg, pitch_deg)`` as in
:mod:`activescout.camera`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class FreeSpace(Protocol):
    """Anything that says where the scout may be: ``CityMap``, the simulator's world,
    a NeRF belief."""

    def is_free(self, points_m: np.ndarray) -> np.ndarray:
        """(...,) bool for points (..., 3) in metres."""
        ...


def sample_candidates(
    rng: np.random.Generator,
    free_space: FreeSpace,
    bounds_xy_m: tuple[tuple[float, float], tuple[float, float]],
    altitude_range_m: tuple[float, float],
    n_waypoints: int = 10,
    n_particles: int = 10,
    yaw_range_deg: tuple[float, float] = (-180.0, 180.0),
    pitch_range_deg: tuple[float, float] = (-90.0, 0.0),
    particle_sigma_m: float = 10.0,
    particle_sigma_deg: tuple[float, float] = (15.0, 5.0),
    max_tries: int = 50,
) -> np.ndarray:
    """(W, P, 5) candidate poses: W waypoints, each with P pose particles around it.

    ``[:, 0]`` is the waypoint itself, uniform over the free space inside
    ``bounds_xy_m = ((x_min, x_max), (y_min, y_max))`` and ``altitude_range_m``, with
    yaw and pitch uniform in their ranges (degrees). Particles ``[:, 1:]`` are the
    waypoint plus Gaussian noise: ``particle_sigma_m`` on position and
    ``particle_sigma_deg = (yaw, pitch)`` on the angles, pitch clipped to its range.
    Every pose is free and inside the bounds and altitude range.

    Rejection sampling in vectorised batches; a particle slot that finds no free
    sample in ``max_tries`` batches takes the waypoint's pose (always free). Raises
    ValueError when fewer than W free waypoints are found (the bounds are all solid).
    """
    if n_waypoints < 1 or n_particles < 1:
        raise ValueError(
            f"need at least one waypoint and particle, got {n_waypoints} x {n_particles}"
        )
    lo = np.array([bounds_xy_m[0][0], bounds_xy_m[1][0], altitude_range_m[0]], dtype=float)
    hi = np.array([bounds_xy_m[0][1], bounds_xy_m[1][1], altitude_range_m[1]], dtype=float)
    if np.any(hi < lo):
        raise ValueError(f"empty sampling box: lower {lo.tolist()}, upper {hi.tolist()}")

    def allowed(xyz: np.ndarray) -> np.ndarray:
        inside = np.all((xyz >= lo) & (xyz <= hi), axis=-1)
        return inside & np.asarray(free_space.is_free(xyz), dtype=bool)

    # Waypoint positions: batches of uniform samples until W are free.
    found: list[np.ndarray] = []
    n_found = 0
    for _ in range(max_tries):
        xyz = rng.uniform(lo, hi, size=(4 * n_waypoints, 3))
        ok = xyz[allowed(xyz)]
        found.append(ok)
        n_found += len(ok)
        if n_found >= n_waypoints:
            break
    if n_found < n_waypoints:
        raise ValueError(
            f"found only {n_found} free waypoints in {max_tries} tries; widen the bounds "
            f"{bounds_xy_m} or the altitude range {altitude_range_m}"
        )
    centre = np.concatenate(found)[:n_waypoints]  # (W, 3)
    yaw = rng.uniform(*yaw_range_deg, size=n_waypoints)
    pitch = rng.uniform(*pitch_range_deg, size=n_waypoints)

    poses = np.empty((n_waypoints, n_particles, 5))
    poses[:, :, :3] = centre[:, None]
    poses[:, :, 3] = yaw[:, None]
    poses[:, :, 4] = pitch[:, None]
    if n_particles > 1:
        # Position particles: resample only the slots that are still not free.
        todo = np.zeros((n_waypoints, n_particles), dtype=bool)
        todo[:, 1:] = True
        for _ in range(max_tries):
            idx = np.nonzero(todo)
            trial = centre[idx[0]] + rng.normal(0.0, particle_sigma_m, size=(len(idx[0]), 3))
            ok = allowed(trial)
            poses[idx[0][ok], idx[1][ok], :3] = trial[ok]
            todo[idx[0][ok], idx[1][ok]] = False
            if not todo.any():
                break
        sigma_yaw, sigma_pitch = particle_sigma_deg
        shape = (n_waypoints, n_particles - 1)
        yaw_p = poses[:, 1:, 3] + rng.normal(0.0, sigma_yaw, size=shape)
        full_circle = yaw_range_deg[1] - yaw_range_deg[0] >= 360.0
        poses[:, 1:, 3] = _wrap_deg(yaw_p) if full_circle else np.clip(yaw_p, *yaw_range_deg)
        poses[:, 1:, 4] = np.clip(poses[:, 1:, 4] + rng.normal(0.0, sigma_pitch, size=shape),
                                  *pitch_range_deg)
    return poses


def _wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angles to [-180, 180)."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0
