"""The straightforward reference for visibility: one trimesh ray per point.

Independent of the renderer (no depth buffer, no pixel sampling): a point is visible
when it is in the field of view (the same test as the renderer's) and the segment from
the camera to it hits no triangle of ``mesh`` before it. Used by the tests as ground
truth and by ``bench/bench_sim.py`` as the baseline; far too slow for the planner.
"""

from __future__ import annotations

import numpy as np
import trimesh

from activescout.camera import Intrinsics, pose_to_matrix
from activescout.sim.visibility import in_view


class RayVisibility:
    """Per-point ray casts against ``mesh`` (buildings; the ground cannot occlude a point
    above it from a camera above it)."""

    def __init__(self, mesh: trimesh.Trimesh, end_slack_m: float = 0.05):
        self.mesh = mesh
        self.end_slack_m = end_slack_m  # a hit this close to the point is the point itself
        self._triangle_lo = mesh.triangles.min(axis=1)
        self._triangle_hi = mesh.triangles.max(axis=1)

    def visible(self, poses: np.ndarray, intrinsics: Intrinsics, points_m: np.ndarray
                ) -> np.ndarray:
        """(n, P) bool for poses (n, 5) and points (P, 3)."""
        poses = np.atleast_2d(poses)
        out = np.zeros((len(poses), len(points_m)), dtype=bool)
        for i, pose in enumerate(poses):  # one batch of rays per pose
            mask = in_view(points_m, pose, intrinsics)[0]
            idx = np.flatnonzero(mask)
            origin = pose_to_matrix(pose)[:3, 3]
            out[i, idx] = self.segments_clear(origin, points_m[idx])
        return out

    def segments_clear(self, origin_m: np.ndarray, points_m: np.ndarray) -> np.ndarray:
        """(P,) bool: no triangle between ``origin_m`` and each point."""
        if len(points_m) == 0:
            return np.zeros(0, dtype=bool)
        offsets = points_m - origin_m
        length = np.linalg.norm(offsets, axis=1)
        directions = offsets / length[:, None]
        origins = np.broadcast_to(origin_m, points_m.shape)
        # Only triangles in the segments' bounding box can block them; trimesh bounds
        # each ray by the mesh it is given, so cropping first keeps its search local.
        lo = np.minimum(points_m.min(axis=0), origin_m)
        hi = np.maximum(points_m.max(axis=0), origin_m)
        near = np.all((self._triangle_hi >= lo) & (self._triangle_lo <= hi), axis=1)
        if not near.any():
            return np.ones(len(points_m), dtype=bool)
        local = self.mesh.submesh([np.flatnonzero(near)], append=True)
        intersector = trimesh.ray.ray_triangle.RayMeshIntersector(local)
        hits, ray_idx, _ = intersector.intersects_location(
            origins, directions, multiple_hits=False)
        clear = np.ones(len(points_m), dtype=bool)
        hit_dist = np.linalg.norm(hits - origin_m, axis=1) if len(hits) else np.zeros(0)
        blocked = hit_dist < length[ray_idx] - self.end_slack_m
        clear[ray_idx[blocked]] = False
        return clear
