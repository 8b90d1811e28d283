"""Scout trajectories between waypoints: a free-space path, min-snap through it, a yaw turn.

:func:`plan_trajectory` turns (current pose, chosen waypoint) into the poses of the
next ``n_steps`` control steps:

1. a shortest path through free space (:func:`free_path`): the straight segment when
   it is free, else Dijkstra on a 3-D lattice of free points around start and goal,
   shortcut greedily, so the scout never flies through a building;
2. rotorpy's ``MinSnap`` (7th-order polynomials, minimum integrated snap) through
   the path points, sampled uniformly in time into the travel steps; yaw goes the
   short way from the start yaw to the goal yaw, pitch is linearly interpolated
   (the camera pitch is independent of the quadrotor's flat outputs);
3. a full 360 deg yaw turn at the goal over the last ``turn_steps`` steps, with the
   pitch modulated by a few degrees (the paper: more views for the NeRF, more
   chances to spot targets).

The polynomial is checked densely for collisions; when the QP fails or the
polynomial leaves free space (it can bulge around a corner of the path), the
trajectory falls back to the piecewise-linear path, which is collision free by
construction, and says why in ``warnings``.

Free space is anything with ``is_free(points (..., 3)) -> bool`` (``CityMap``, the
simulator's world, a NeRF belief); segments are checked by sampling it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from activescout.planning.candidates import FreeSpace

#: Spacing (metres) of the samples that check a segment against free space; finer
#: than the 2 m height raster of ``CityMap``.
SEGMENT_STEP_M = 1.0
#: Min-snap attempts: the path is cut into about this many pieces of similar length
#: (a straight path stays one piece); a later attempt runs when the earlier one fails.
MINSNAP_PIECES = (12, 24)


@dataclass
class Trajectory:
    """Poses for the next control steps.

    poses: (n_steps, 5) ``(x_m, y_m, z_m, yaw_deg, pitch_deg)``; the start pose is not
        included, the last travel pose is at the goal, then the yaw turn.
    warnings: why a fallback was taken (empty when min-snap worked).
    path_m: (k, 3) the free-space path the trajectory follows (start ... goal).
    method: ``"minsnap"``, ``"linear"`` (fallback) or ``"hover"`` (start = goal, or no
        free path found); ``"hold"``: a scout of several that no admissible candidate
        keeps clear of the others (planning.planner.ScoutPlanner.plan_joint).
    """

    poses: np.ndarray
    warnings: list[str] = field(default_factory=list)
    path_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    method: str = "minsnap"


def plan_trajectory(
    start_pose: np.ndarray,
    goal_pose: np.ndarray,
    free_space: FreeSpace,
    n_steps: int = 30,
    turn_steps: int = 10,
    rng: np.random.Generator | None = None,
    pitch_wobble_deg: float = 5.0,
    clearance_m: float = 8.0,
    max_lattice_nodes: int = 3000,
) -> Trajectory:
    """Poses (n_steps, 5) from ``start_pose`` (5,) to ``goal_pose`` (5,), ending with a
    full yaw turn over the last ``turn_steps`` steps.

    ``rng`` (optional) draws the phase of the pitch modulation; without it the phase
    is zero. ``clearance_m`` is the margin kept from buildings by the path's interior
    points (start and goal only need to be free themselves).
    """
    start_pose = np.asarray(start_pose, dtype=np.float64)
    goal_pose = np.asarray(goal_pose, dtype=np.float64)
    if start_pose.shape != (5,) or goal_pose.shape != (5,):
        raise ValueError(f"poses are (5,) arrays, got {start_pose.shape} and {goal_pose.shape}")
    if not 0 <= turn_steps < n_steps:
        raise ValueError(f"need 0 <= turn_steps < n_steps, got {turn_steps} and {n_steps}")
    n_travel = n_steps - turn_steps
    warnings: list[str] = []
    start, goal = start_pose[:3], goal_pose[:3]
    if not free_space.is_free(goal[None])[0]:
        warnings.append(f"goal {np.round(goal, 1).tolist()} is not in free space; hovering")
        goal = start
        goal_pose = np.r_[start, goal_pose[3:]]
    if free_space.is_free(start[None])[0]:
        path = free_path(start, goal, free_space, clearance_m, max_lattice_nodes)
    else:
        path = _escape_path(start, goal, free_space, clearance_m, max_lattice_nodes, warnings)
    if path is None:
        warnings.append("no free path from start to goal; hovering at the start")
        path, goal_pose = start[None], np.r_[start, goal_pose[3:]]

    yaw_deg = start_pose[3] + _wrap_deg(goal_pose[3] - start_pose[3]) * _travel_fraction(n_travel)
    pitch_deg = start_pose[4] + (goal_pose[4] - start_pose[4]) * _travel_fraction(n_travel)
    length_m = _path_length(path)
    if length_m < 0.5:
        xyz, method = np.repeat(path[-1:], n_travel, axis=0), "hover"
    else:
        xyz, yaw_ms, why = _minsnap_positions(path, start_pose[3], goal_pose[3], n_travel,
                                              free_space)
        if xyz is not None:
            method, yaw_deg = "minsnap", yaw_ms
        else:
            warnings.append(f"min-snap fallback to the linear path: {why}")
            xyz, method = _polyline_at(path, _travel_fraction(n_travel)), "linear"
            xyz = _snap_to_free(xyz, path, free_space, warnings)

    travel = np.column_stack([xyz, _wrap_deg(yaw_deg), pitch_deg])
    turn = _yaw_turn(goal_pose, turn_steps, pitch_wobble_deg, rng)
    return Trajectory(np.vstack([travel, turn]), warnings, path, method)


def nominal_legs(start_m: np.ndarray, goals_m: np.ndarray, n_steps: int,
                 turn_steps: int) -> np.ndarray:
    """(W, n_steps, 3) where :func:`plan_trajectory` puts the scout at each control step
    of a straight free leg from ``start_m`` (3,) to each of ``goals_m`` (W, 3): one
    min-snap piece with zero velocity, acceleration and jerk at both ends, the degree-7
    smoothstep of time, then the goal during the yaw turn (the planner's stand-in for
    the legs of candidates it does not plan)."""
    tau = _travel_fraction(n_steps - turn_steps)
    fraction = np.r_[tau**4 * (35.0 - 84.0 * tau + 70.0 * tau**2 - 20.0 * tau**3),
                     np.ones(turn_steps)]
    start_m = np.asarray(start_m, dtype=np.float64)
    goals_m = np.asarray(goals_m, dtype=np.float64).reshape(-1, 3)
    return start_m + fraction[None, :, None] * (goals_m - start_m)[:, None, :]


# --- free-space path --------------------------------------------------------------------------


def free_path(start_m: np.ndarray, goal_m: np.ndarray, free_space: FreeSpace,
              clearance_m: float = 8.0, max_nodes: int = 3000,
              attempts: int = 3) -> np.ndarray | None:
    """(k, 3) a short collision-free polyline from start to goal, or None.

    The straight segment when it is free; else Dijkstra on a lattice of free points
    (at most ``max_nodes``) in a box around start and goal, 26-connected by free
    segments, then greedily shortcut. When no path is found the box grows (twice as
    much margin) up to ``attempts`` times.
    """
    start_m, goal_m = np.asarray(start_m, float), np.asarray(goal_m, float)
    if np.linalg.norm(goal_m - start_m) < 1e-6:
        return start_m[None].copy()
    if segments_free(free_space, start_m[None], goal_m[None], skip_start=True)[0]:
        return np.stack([start_m, goal_m])
    margin_m = max(40.0, 0.25 * float(np.linalg.norm(goal_m[:2] - start_m[:2])))
    for _ in range(attempts):
        path = _lattice_path(start_m, goal_m, free_space, margin_m, clearance_m, max_nodes)
        if path is not None:
            return _shortcut(path, free_space, clearance_m)
        margin_m *= 2.0
    return None


def _escape_path(start_m: np.ndarray, goal_m: np.ndarray, free_space: FreeSpace,
                 clearance_m: float, max_nodes: int, warnings: list[str],
                 tries: int = 4) -> np.ndarray | None:
    """A path from a start the free space calls occupied: straight out to a nearby free
    point, then :func:`free_path` on. The scout is physically there (the simulator keeps
    it out of buildings), so its belief is wrong or, next to a wall, too cautious; a
    planner that refused to leave would hover there for the rest of the episode. The
    escape points are tried nearest first (of those equally near, nearest the goal)."""
    where = np.round(start_m, 1).tolist()
    for escape in escape_points(start_m, goal_m, free_space)[:tries]:
        rest = free_path(escape, goal_m, free_space, clearance_m, max_nodes)
        if rest is not None:
            warnings.append(f"start {where} is not in free space; leaving straight to the "
                            f"free point {np.round(escape, 1).tolist()} "
                            f"({np.linalg.norm(escape - start_m):.0f} m away)")
            return np.vstack([start_m, rest])
    warnings.append(f"start {where} is not in free space and no free point near it "
                    "leads to the goal")
    return None


def escape_points(start_m: np.ndarray, goal_m: np.ndarray, free_space: FreeSpace,
                  max_radius_m: float = 32.0, step_m: float = 2.0,
                  directions: int = 64) -> np.ndarray:
    """(k, 3) free points on spheres of growing radius around ``start_m`` (every
    ``step_m`` up to ``max_radius_m``, ``directions`` points each), nearest first and,
    at one radius, nearest ``goal_m`` first."""
    i = np.arange(directions) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / directions)  # a Fibonacci sphere: even coverage
    azimuth = np.pi * (1.0 + 5.0**0.5) * i
    unit = np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                            np.cos(polar)])
    radii = np.arange(step_m, max_radius_m + 1e-9, step_m)
    points = (start_m + radii[:, None, None] * unit[None]).reshape(-1, 3)
    free = np.asarray(free_space.is_free(points), dtype=bool)
    radius = np.repeat(radii, directions)[free]
    points = points[free]
    order = np.lexsort((np.linalg.norm(points - goal_m, axis=1), radius))
    return points[order]


def segments_free(free_space: FreeSpace, a_m: np.ndarray, b_m: np.ndarray,
                  step_m: float = SEGMENT_STEP_M, clearance_m: float = 0.0,
                  skip_start: bool = False, batch: int = 4096) -> np.ndarray:
    """(E,) True for each segment a (E, 3) -> b (E, 3) whose samples, at most ``step_m``
    apart, are all free (with ``clearance_m``, see :func:`free_with_clearance`).
    ``skip_start`` ignores the first sample (a start point that is itself not free)."""
    a_m, b_m = np.atleast_2d(a_m), np.atleast_2d(b_m)
    out = np.empty(len(a_m), dtype=bool)
    for i in range(0, len(a_m), batch):
        a, b = a_m[i : i + batch], b_m[i : i + batch]
        # Samples at fixed arc lengths 0, step, 2 step, ..., end, from the endpoint that
        # comes first in (x, y, z) order: a segment gets the same samples whichever way
        # round and in whichever batch it is checked.
        flip = _lex_less(b, a)
        lo = np.where(flip[:, None], b, a)
        hi = np.where(flip[:, None], a, b)
        length = np.linalg.norm(hi - lo, axis=-1)
        k = np.arange(int(np.ceil(length.max(initial=0.0) / step_m)) + 1)
        arc = np.minimum(k[None] * step_m, length[:, None])  # (E, n)
        t = np.divide(arc, length[:, None], out=np.ones_like(arc), where=length[:, None] > 0)
        samples = lo[:, None] + t[..., None] * (hi - lo)[:, None]
        free = free_with_clearance(free_space, samples, clearance_m)
        if skip_start:  # ignore the samples that are the start point a
            free |= np.where(flip[:, None], arc >= length[:, None], arc <= 0)
        out[i : i + batch] = free.all(axis=1)
    return out


def _lex_less(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(E,) True where point p (E, 3) comes before q in (x, y, z) order."""
    less, equal = p < q, p == q
    return less[:, 0] | (equal[:, 0] & (less[:, 1] | (equal[:, 1] & less[:, 2])))


def free_with_clearance(free_space: FreeSpace, points_m: np.ndarray,
                        clearance_m: float = 0.0) -> np.ndarray:
    """(...,) True where the point and its six neighbours ``clearance_m`` away along
    the axes are free."""
    points_m = np.asarray(points_m, dtype=np.float64)
    ok = np.asarray(free_space.is_free(points_m), dtype=bool)
    if clearance_m > 0:
        for axis, sign in product(range(3), (-1.0, 1.0)):
            offset = np.zeros(3)
            offset[axis] = sign * clearance_m
            ok &= np.asarray(free_space.is_free(points_m + offset), dtype=bool)
    return ok


def _lattice_path(start: np.ndarray, goal: np.ndarray, free_space: FreeSpace, margin_m: float,
                  clearance_m: float, max_nodes: int) -> np.ndarray | None:
    lo = np.minimum(start, goal) - margin_m
    hi = np.maximum(start, goal) + margin_m
    lo[2] = max(lo[2], clearance_m)
    extent = np.maximum(hi - lo, 1.0)
    spacing = max(2.0 * clearance_m, 4.0, float(np.prod(extent) / max_nodes) ** (1 / 3))
    counts = np.maximum(2, np.ceil(extent / spacing).astype(int) + 1)
    axes = [np.linspace(lo[i], hi[i], counts[i]) for i in range(3)]
    grid_idx = np.stack(np.meshgrid(*[np.arange(c) for c in counts], indexing="ij"), -1)
    grid_idx = grid_idx.reshape(-1, 3)
    nodes = np.column_stack([axes[i][grid_idx[:, i]] for i in range(3)])
    free = free_with_clearance(free_space, nodes, clearance_m)

    # 26-connectivity: the 13 offsets with a positive first non-zero component.
    rows, cols = [], []
    flat = np.ravel_multi_index(grid_idx.T, counts)
    for off in product((-1, 0, 1), repeat=3):
        off = np.array(off)
        if not off.any() or off[np.flatnonzero(off)[0]] < 0:
            continue
        other = grid_idx + off
        inside = np.all((other >= 0) & (other < counts), axis=1)
        a = flat[inside]
        b = np.ravel_multi_index(other[inside].T, counts)
        keep = free[a] & free[b]
        rows.append(a[keep])
        cols.append(b[keep])
    a, b = np.concatenate(rows), np.concatenate(cols)
    ok = segments_free(free_space, nodes[a], nodes[b])
    a, b = a[ok], b[ok]

    # Start (node n) and goal (node n + 1) join the free lattice nodes near them.
    n = len(nodes)
    free_idx = np.flatnonzero(free)
    links_a, links_b = [a, b], [b, a]
    for k, point in ((n, start), (n + 1, goal)):
        d = np.linalg.norm(nodes[free_idx] - point, axis=1)
        near = free_idx[d <= 2.0 * spacing]
        ok = segments_free(free_space, np.repeat(point[None], len(near), 0), nodes[near],
                           skip_start=True)
        links_a += [np.full(ok.sum(), k), near[ok]]
        links_b += [near[ok], np.full(ok.sum(), k)]
    all_nodes = np.vstack([nodes, start, goal])
    ia, ib = np.concatenate(links_a), np.concatenate(links_b)
    length = np.linalg.norm(all_nodes[ia] - all_nodes[ib], axis=1) + 1e-9
    graph = coo_matrix((length, (ia, ib)), shape=(n + 2, n + 2)).tocsr()
    dist, pred = dijkstra(graph, indices=n, return_predecessors=True)
    if not np.isfinite(dist[n + 1]):
        return None
    path = [n + 1]
    while path[-1] != n:
        path.append(int(pred[path[-1]]))
    return all_nodes[path[::-1]]


def _shortcut(path: np.ndarray, free_space: FreeSpace, clearance_m: float) -> np.ndarray:
    """Greedy shortcutting: from each kept point jump to the farthest later point the
    segment to which is free (with clearance; the final hop to the goal without,
    since the goal itself may sit close to a roof)."""
    keep = [0]
    i = 0
    while i < len(path) - 1:
        later = np.arange(i + 1, len(path))
        a = np.repeat(path[i][None], len(later), 0)
        ok = segments_free(free_space, a, path[later], clearance_m=clearance_m, skip_start=True)
        ok[-1] |= segments_free(free_space, path[i][None], path[-1][None], skip_start=True)[0]
        ok[0] = True  # the lattice edge itself is free
        i = int(later[np.flatnonzero(ok).max()])
        keep.append(i)
    return path[keep]


# --- min-snap ---------------------------------------------------------------------------------


def _minsnap_positions(path: np.ndarray, yaw_start_deg: float, yaw_goal_deg: float,
                       n_travel: int, free_space: FreeSpace):
    """(n_travel, 3) positions and (n_travel,) yaw in degrees from rotorpy MinSnap
    through ``path``, or (None, None, reason)."""
    reason = ""
    for pieces in MINSNAP_PIECES:
        # Cutting the path into pieces of similar length keeps the QP well conditioned
        # (rotorpy's QP often fails on a 900 m segment next to a 40 m one) and pins the
        # polynomial to the straight runs, so it bulges less around the corners.
        points = _split(path, pieces)
        try:
            traj, total_s = _solve_minsnap(points, yaw_start_deg, yaw_goal_deg, n_travel)
        except Exception as exc:  # the QP or rotorpy's bookkeeping failed
            reason = f"QP failed ({type(exc).__name__}: {exc})"
            continue
        dense_t = np.linspace(0.0, total_s, max(8 * n_travel, int(_path_length(path)) + 1))
        dense_xyz, _ = _evaluate(traj, dense_t)
        if not np.all(np.isfinite(dense_xyz)):
            reason = "QP returned a non-finite trajectory"
            continue
        if np.all(free_space.is_free(dense_xyz)):
            t = total_s * _travel_fraction(n_travel)
            xyz, yaw_rad = _evaluate(traj, t)
            xyz[-1] = path[-1]  # exactly at the waypoint
            return xyz, np.rad2deg(yaw_rad), ""
        reason = "the polynomial leaves free space"
    return None, None, reason


def _solve_minsnap(points: np.ndarray, yaw_start_deg: float, yaw_goal_deg: float,
                   n_travel: int):
    from rotorpy.trajectories.minsnap import MinSnap

    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    points = points[np.r_[True, seg > 0.5]]  # rotorpy drops short segments inconsistently
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    # Time is normalised to one second per control step: the samples are uniform in
    # time anyway, and segment durations of order 1 keep the QP (t^7 terms) well
    # conditioned where metres-per-second time would reach 1e20.
    total_s = float(n_travel)
    v_avg = seg.sum() / total_s
    frac = np.r_[0.0, np.cumsum(seg)] / seg.sum()
    yaw_rad = np.deg2rad(yaw_start_deg + _wrap_deg(yaw_goal_deg - yaw_start_deg) * frac)
    traj = MinSnap(points, yaw_angles=yaw_rad, v_avg=v_avg, v_max=4.0 * v_avg,
                   yaw_rate_max=100.0, verbose=False)
    return traj, total_s


def _evaluate(traj, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised evaluation of a rotorpy MinSnap at times ``t`` (T,): (T, 3), (T,)."""
    t = np.clip(t, traj.t_keyframes[0], traj.t_keyframes[-1])
    seg = np.clip(np.searchsorted(traj.t_keyframes, t, side="right") - 1, 0,
                  len(traj.delta_t) - 1)
    local = t - traj.t_keyframes[seg]
    powers = local[:, None] ** np.arange(7, -1, -1)  # highest degree first, as np.polyval
    xyz = np.einsum("tkd,td->tk", traj.x_poly[seg], powers)
    yaw = np.einsum("td,td->t", traj.yaw_poly[seg, 0], powers)
    return xyz, yaw


# --- small helpers ----------------------------------------------------------------------------


def _yaw_turn(goal_pose: np.ndarray, turn_steps: int, wobble_deg: float,
              rng: np.random.Generator | None) -> np.ndarray:
    """(turn_steps, 5) a full turn on the spot, ending at the goal yaw again."""
    k = np.arange(1, turn_steps + 1) / max(turn_steps, 1)
    phase = rng.uniform(0.0, 2 * np.pi) if rng is not None else 0.0
    yaw = _wrap_deg(goal_pose[3] + 360.0 * k)
    pitch = np.clip(goal_pose[4] + wobble_deg * np.sin(2 * np.pi * k + phase), -90.0, 90.0)
    return np.column_stack([np.repeat(goal_pose[None, :3], turn_steps, 0), yaw, pitch])


#: Camera rules of a leg: ``turn`` (the paper's: the yaw goes the short way to the goal
#: yaw, then a full turn with the pitch wobbling) or ``reference`` (the default,
#: :func:`reference_camera_sweep`).
CAMERA_SWEEPS = ("turn", "reference")


def reference_camera_sweep(poses: np.ndarray, start_pose: np.ndarray, goal_pose: np.ndarray,
                           turn_steps: int, rng: np.random.Generator,
                           pitch_range_deg: tuple[float, float] = (-85.0, 0.0)) -> np.ndarray:
    """A leg's poses (n, 5) with the reference code's camera (``agents.py: step``): over
    the travel the yaw sweeps ``linspace(start yaw, goal yaw + 360)`` and the pitch goes
    linearly from the start's to the goal's; the last ``turn_steps`` views sweep the yaw
    from the start yaw to the goal yaw + 360 again, with the pitch uniform in
    ``pitch_range_deg`` but for the last view, at the goal pitch. Positions are kept."""
    out = np.array(poses, dtype=np.float64, copy=True)
    n_travel = len(out) - turn_steps
    start_yaw, goal_yaw = float(start_pose[3]), float(goal_pose[3]) + 360.0
    out[:n_travel, 3] = _wrap_deg(np.linspace(start_yaw, goal_yaw, n_travel))
    out[:n_travel, 4] = np.linspace(start_pose[4], goal_pose[4], n_travel)
    if turn_steps:
        out[n_travel:, 3] = _wrap_deg(np.linspace(start_yaw, goal_yaw, turn_steps))
        pitch = rng.uniform(*pitch_range_deg, size=turn_steps)
        pitch[-1] = goal_pose[4]
        out[n_travel:, 4] = pitch
    return out


def _snap_to_free(xyz: np.ndarray, path: np.ndarray, free_space: FreeSpace,
                  warnings: list[str]) -> np.ndarray:
    """Points of the linear path lie on segments checked free at 1 m spacing; one that
    still grazes a building between those samples moves to the nearest path vertex."""
    bad = ~np.asarray(free_space.is_free(xyz), dtype=bool)
    if bad.any():
        nearest = np.linalg.norm(xyz[bad, None] - path[None], axis=-1).argmin(axis=1)
        xyz = xyz.copy()
        xyz[bad] = path[nearest]
        warnings.append(f"{int(bad.sum())} linear-path poses grazed a building; moved to the path")
    return xyz


def _travel_fraction(n_travel: int) -> np.ndarray:
    """(n_travel,) fractions 1/n ... 1 of the way: the poses after the start."""
    return np.arange(1, n_travel + 1) / n_travel


def _polyline_at(path: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions of a polyline (each lies on a free segment)."""
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    s = fraction * cum[-1]
    return np.column_stack([np.interp(s, cum, path[:, i]) for i in range(3)])


def _split(path: np.ndarray, pieces: int) -> np.ndarray:
    """The polyline with every segment cut into pieces of about ``length / pieces``; a
    two-point path (a straight line, where min-snap cannot bulge) is left whole."""
    if len(path) <= 2:
        return path
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    n = np.maximum(1, np.ceil(seg / (seg.sum() / pieces)).astype(int))
    parts = [a + (b - a) * (np.arange(k)[:, None] / k) for a, b, k in zip(path[:-1], path[1:], n,
                                                                          strict=True)]
    return np.vstack([*parts, path[-1:]])


def _path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def _wrap_deg(angle_deg):
    """Angles to [-180, 180)."""
    return (np.asarray(angle_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
