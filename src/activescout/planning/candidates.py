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
    aims_xy_m: np.ndarray | None = None,
    aim_radius_m: float = 50.0,
) -> np.ndarray:
    """(W, P, 5) candidate poses: W waypoints, each with P pose particles around it.

    ``[:, 0]`` is the waypoint itself, uniform over the free space inside
    ``bounds_xy_m = ((x_min, x_max), (y_min, y_max))`` and ``altitude_range_m``, with
    yaw and pitch uniform in their ranges (degrees). With ``aims_xy_m`` (A, 2), A <= W
    (:func:`entropy_aims`), the last A waypoints are each uniform over the free part of
    the vertical cylinder of ``aim_radius_m`` around its aim instead (an aim with no free
    point there falls back to the uniform draw); A = 0 draws exactly as without.
    Particles ``[:, 1:]`` are the waypoint plus Gaussian noise: ``particle_sigma_m`` on
    position and ``particle_sigma_deg = (yaw, pitch)`` on the angles, pitch clipped to
    its range.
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

    aims = np.zeros((0, 2)) if aims_xy_m is None else np.asarray(aims_xy_m, dtype=float)
    if len(aims) > n_waypoints:
        raise ValueError(f"{len(aims)} aims for {n_waypoints} waypoints")
    uniform = _uniform_free(rng, allowed, lo, hi, n_waypoints - len(aims), max_tries)
    near = _free_near(rng, allowed, aims, aim_radius_m, lo[2], hi[2], max_tries)
    missed = n_waypoints - len(uniform) - len(near)
    centre = np.concatenate([uniform, near, _uniform_free(rng, allowed, lo, hi, missed,
                                                          max_tries)])  # (W, 3)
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


def entropy_aims(rng: np.random.Generator, weights: np.ndarray, cells_xy_m: np.ndarray,
                 n_aims: int) -> np.ndarray:
    """(n_aims, 2) filter cell centres drawn in proportion to their share of the filters'
    entropy, sum over filters of ``-w log w`` (``weights`` (F, N), ``cells_xy_m`` (N, 2)):
    where the belief is spread, which is where a view can still teach something. A found
    target's peaked filter adds almost nothing; the spare, spread over the cells no view
    has seen, adds most. Cells seen from few places (a narrow street between tall
    buildings) are seen by a third of the waypoints within 50 m of them against under
    2 % of uniform ones (docs/results.md, "What finds the last target")."""
    w = np.clip(np.asarray(weights, dtype=np.float64), 1e-300, None)
    share = -(w * np.log(w)).sum(axis=0)  # >= 0: every weight is in (0, 1]
    if n_aims < 1 or share.sum() < 1e-12:  # every filter peaked: nowhere to aim
        return np.zeros((0, 2))
    cells = rng.choice(len(share), size=n_aims, p=share / share.sum())
    return np.asarray(cells_xy_m, dtype=float).reshape(-1, 2)[cells]


def _uniform_free(rng: np.random.Generator, allowed, lo: np.ndarray, hi: np.ndarray,
                  n: int, max_tries: int) -> np.ndarray:
    """(n, 3) positions uniform over the allowed part of the box [lo, hi]: batches of
    uniform samples until n are allowed."""
    found: list[np.ndarray] = [np.zeros((0, 3))]
    n_found = 0
    for _ in range(max_tries if n > 0 else 0):
        xyz = rng.uniform(lo, hi, size=(4 * n, 3))
        ok = xyz[allowed(xyz)]
        found.append(ok)
        n_found += len(ok)
        if n_found >= n:
            break
    if n_found < n:
        raise ValueError(
            f"found only {n_found} free waypoints in {max_tries} tries; widen the bounds "
            f"({lo[:2].tolist()} to {hi[:2].tolist()}) or the altitude range "
            f"({lo[2]}, {hi[2]})"
        )
    return np.concatenate(found)[:n]


def _free_near(rng: np.random.Generator, allowed, aims_xy_m: np.ndarray, radius_m: float,
               z_lo_m: float, z_hi_m: float, max_tries: int) -> np.ndarray:
    """(<= A, 3) one allowed position per aim (A, 2), uniform over the disc of ``radius_m``
    around it at an altitude uniform in [z_lo_m, z_hi_m]; aims that find none in
    ``max_tries`` batches are left out. All aims in one batch per try."""
    out = np.full((len(aims_xy_m), 3), np.nan)
    todo = np.arange(len(aims_xy_m))
    for _ in range(max_tries if len(todo) else 0):
        r = radius_m * np.sqrt(rng.uniform(size=len(todo)))
        theta = rng.uniform(0.0, 2.0 * np.pi, size=len(todo))
        trial = np.column_stack([aims_xy_m[todo, 0] + r * np.cos(theta),
                                 aims_xy_m[todo, 1] + r * np.sin(theta),
                                 rng.uniform(z_lo_m, z_hi_m, size=len(todo))])
        ok = allowed(trial)
        out[todo[ok]] = trial[ok]
        todo = todo[~ok]
        if not len(todo):
            break
    return out[~np.isnan(out[:, 0])]


def _wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angles to [-180, 180)."""
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0
