"""Where several scouts start, and how far apart they keep.

Survey starts (``scouts`` = K): scout 0 starts where a single scout does, at the scene's
start (snapped to free space by :func:`~activescout.episode.survey.free_position_near`);
scouts 1..K-1 start evenly on a circle around it, the first on the +x side, at the
survey altitude. The circle's radius is half the distance from the start to the nearer
edge of the filter grid (:data:`SPREAD_OF_HALF_EXTENT`), so the scouts spread over the
grid and every start stays inside it; each is snapped to free space the same way.
Starts closer than ``scout_separation_m`` to another (a snap that lands two scouts
together, or more scouts than the circle holds) are refused with a UserError before a
run folder exists.

Separation while planning (``ScoutPlanner.plan_joint``, docs/design.md "Several
scouts"): a scout's waypoint keeps ``scout_separation_m`` (3-D) from the waypoints chosen
before it, and its leg keeps it at every control step from the other scouts at the same
step (:func:`activescout.planning.planner.paths_apart`); a scout with no such candidate
holds its pose for the leg. The episode still warns when two scouts pass closer (the
simulator's hold outside a real building can cause it).
"""

from __future__ import annotations

import numpy as np

from activescout.episode.survey import free_position_near
from activescout.errors import UserError

#: Radius of the circle of survey starts, as a fraction of the smaller half extent of
#: the grid measured from the start (0.5: half way to the nearer edge).
SPREAD_OF_HALF_EXTENT = 0.5


def survey_starts(scene, free_space, n_scouts: int, separation_m: float) -> np.ndarray:
    """(K, 3) free survey positions of ``n_scouts`` scouts (module docstring)."""
    x, y, _ = scene.start_m
    centre = np.array([x, y, scene.survey_altitude_m], dtype=float)
    (x0, x1), (y0, y1) = scene.grid_x_m, scene.grid_y_m
    radius_m = SPREAD_OF_HALF_EXTENT * max(min(x - x0, x1 - x, y - y0, y1 - y), 0.0)
    angles = 2.0 * np.pi * np.arange(n_scouts - 1) / max(n_scouts - 1, 1)
    wanted = [centre] + [centre + radius_m * np.array([np.cos(a), np.sin(a), 0.0])
                         for a in angles]
    starts = []
    for k, position in enumerate(wanted):
        try:
            starts.append(free_position_near(free_space, position))
        except ValueError as exc:
            if k == 0:
                raise  # the single scout's own start: not a question of several scouts
            raise UserError(f"--scouts {n_scouts}: scout {k} finds no free survey start "
                            f"({exc}); use fewer scouts") from exc
    starts = np.array(starts)
    closest_m = closest_pair_m(starts)
    if closest_m < separation_m:
        raise UserError(
            f"--scouts {n_scouts}: only survey starts {closest_m:.0f} m apart fit on "
            f"a {radius_m:.0f} m circle in free space, under --scout-separation-m "
            f"{separation_m:g}; use fewer scouts or a smaller separation")
    return starts


def closest_pair_m(positions_m: np.ndarray) -> float:
    """The least distance between two of the K scouts at positions (..., K, >=3), over
    every leading index (e.g. the control steps of a leg); inf with one scout."""
    positions_m = np.asarray(positions_m, dtype=float)[..., :3]
    n_scouts = positions_m.shape[-2]
    if n_scouts < 2:
        return float("inf")
    gaps = np.linalg.norm(positions_m[..., :, None, :] - positions_m[..., None, :, :], axis=-1)
    gaps[..., np.arange(n_scouts), np.arange(n_scouts)] = np.inf
    return float(gaps.min())

