"""`World`: a `CityMap` and its targets in one headless pyrender scene.

Everything the scout perceives goes through here: RGB-D renders, target detections
(exact per-target pixel masks from a segmentation pass, which includes the depth test
against the city), and the filter cells a view sees: by default line of sight over the
city's height field (:mod:`activescout.sim.heightfield`), or, as the reference,
low-resolution occluder depth renders compared with the projected cell centres
(``visibility="render"``). Poses follow :mod:`activescout.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from activescout.camera import (
    SKY_DEPTH_M,
    Intrinsics,
    pose_to_matrix,
    validate_pose,
    world_rays,
    yaw_turn,
)
from activescout.errors import UserError
from activescout.maps.city import CityMap
from activescout.sensing import (
    DEFAULT_DETECT_RULE,
    DEFAULT_RANGE_M,
    DEFAULT_VISIBILITY,
    DETECT_RULES,
    SPRITE_PX,
    VISIBILITY_METHODS,
    sensing_ranges_m,
)
from activescout.sim.headless import pyrender, shared_renderer
from activescout.sim.heightfield import HeightFieldVisibility
from activescout.sim.shading import Sun, split_ground, sun_shaded, target_box
from activescout.sim.visibility import (
    DEFAULT_TOLERANCE_M,
    MIN_TARGET_PIXELS,
    in_view,
    sprite_points,
    visible_in_depth,
    within_range,
)

#: Sky colour of RGB renders (RGBA, 0-1).
SKY_RGBA = (0.62, 0.75, 0.90, 1.0)
#: Side of the default low-resolution visibility render (px). On the bundled cities 128 px
#: agrees with per-cell ray casts on 99.2-99.8 % of in-view cells (96 px: 98.0-99.5 %,
#: 64 px: 97.9-99 %); a view costs ~3 ms of fixed work plus ~1 ms per 64 x 64 pixels,
#: so the yaw-turn union of 100 candidates stays under 3 s.
VISIBILITY_PX = 128
ZNEAR_M = 0.5
_FLAGS_RGB = pyrender.RenderFlags.FLAT  # lighting is baked into the vertex colours
# SEG disables multisampling, so every depth sample lies at its pixel centre, matching
# camera.project_points / world_rays exactly.
_FLAGS_SEG = pyrender.RenderFlags.SEG


class InvalidPoseError(UserError, ValueError):
    """A pose the scout cannot have: NaN, below ground, inside a building."""


@dataclass(frozen=True)
class Detection:
    """One detected target: its index, its 3-D position recovered from the depth image
    (mean of its back-projected pixels: a point on the visible faces, so biased towards
    the camera by at most half the box size), and how many pixels it covered."""

    target_index: int
    position_m: np.ndarray
    pixels: int


class World:
    """The city mesh and the targets (coloured boxes) in one pyrender scene."""

    def __init__(
        self,
        city: CityMap,
        intrinsics: Intrinsics = Intrinsics(),
        visibility_px: int = VISIBILITY_PX,
        sun: Sun = Sun(),
        detect_rule: str = DEFAULT_DETECT_RULE,
        detect_range_m: float = DEFAULT_RANGE_M,
        seen_range_m: float = 0.0,
        visibility: str = DEFAULT_VISIBILITY,
        cell_altitude_m: float = 0.0,
    ):
        self.city = city
        #: Default method of :meth:`visible_cells` (one of
        #: :data:`~activescout.sensing.VISIBILITY_METHODS`): line of sight over the height
        #: field (no GL; tens of times faster, and as close to per-cell ray casts as the
        #: render, tests/test_heightfield.py) or depth renders (the reference).
        self.visibility = _check_method(visibility)
        self._heightfield = HeightFieldVisibility(city.heights)
        self.intrinsics = intrinsics
        aspect = intrinsics.height_px / intrinsics.width_px
        #: Default intrinsics of visibility renders: same FOV, low resolution.
        self.visibility_intrinsics = intrinsics.scaled(
            visibility_px, max(1, round(visibility_px * aspect))
        )
        self.sun = sun
        shared_renderer(intrinsics.width_px, intrinsics.height_px)  # fail early if no GL
        self.scene = pyrender.Scene(bg_color=SKY_RGBA, ambient_light=(1.0, 1.0, 1.0))
        buildings, ground = split_ground(city.mesh)
        # One node, two primitives: where a wall meets the ground both lie at the same
        # depth, and pyrender draws nodes at equal distance in set order (by object id),
        # so as two nodes those pixels took the wall's colour in one process and the
        # ground's in the next (1-4 pixels per image, enough to change a NeRF run). A
        # mesh's primitives are drawn in list order.
        self._city = self.scene.add(
            _mesh([sun_shaded(buildings, sun), sun_shaded(ground, sun)]), name="city")
        # Depth-only passes need no colours, so they draw the buildings with shared
        # vertices: ~7x fewer vertices to transform (llvmpipe's vertex stage is serial),
        # and the ground on its own; both are hidden but for the passes that ask for them.
        self._occluders = self.scene.add(_occluder_mesh(buildings), name="occluders")
        self._ground = self.scene.add(_mesh(ground), name="ground")
        for node in (self._occluders, self._ground):
            node.mesh.is_visible = False
        extent_m = float(np.linalg.norm(np.ptp(city.mesh.bounds, axis=0)))
        self._camera = pyrender.IntrinsicsCamera(
            1.0, 1.0, 0.0, 0.0, znear=ZNEAR_M, zfar=2.0 * extent_m + 2000.0
        )
        self._camera_node = self.scene.add(self._camera, pose=np.eye(4), name="camera")
        self._target_nodes: list[pyrender.Node] = []
        self.targets_m = np.zeros((0, 3))
        #: Filter cell centres lifted to the scene's cell altitude (``cell_altitude_m``
        #: where set, else the targets'): the points whose line of sight makes a cell seen.
        self.cell_points_m = city.grid.points_at(city.scene.cell_altitude(cell_altitude_m))
        self.detect_rule = detect_rule
        #: Farthest range at which the sensor camera can detect a target, and at which a
        #: cell counts as seen (metres); see :func:`sensing_ranges_m`.
        self.detection_range_m, self.seen_range_m = sensing_ranges_m(
            detect_rule, detect_range_m, seen_range_m, intrinsics, city.scene.target_size_m
        )

    # --- targets ---------------------------------------------------------------------

    def set_targets(self, positions_m: np.ndarray) -> None:
        """Place target boxes (side ``scene.target_size_m``) centred at ``positions_m``
        (m, 3); target i keeps colour ``TARGET_COLOURS[i]``."""
        positions_m = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(positions_m)):
            raise ValueError("target positions contain NaN or infinity")
        size_m = self.city.scene.target_size_m
        while len(self._target_nodes) < len(positions_m):
            index = len(self._target_nodes)
            node = self.scene.add(_mesh(target_box(size_m, index, self.sun)), name=f"target{index}")
            self._target_nodes.append(node)
        for index, node in enumerate(self._target_nodes):
            shown = index < len(positions_m)
            node.mesh.is_visible = shown
            if shown:
                pose = np.eye(4)
                pose[:3, 3] = positions_m[index]
                self.scene.set_pose(node, pose)
        self.targets_m = positions_m.copy()

    # --- rendering ---------------------------------------------------------------------

    def render(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RGB (H, W, 3) uint8 and z-depth (H, W) float32 metres (SKY_DEPTH_M where no
        surface), targets included, at :attr:`intrinsics`."""
        pose = self.check_poses(pose).reshape(5)
        renderer = self._aim(pose, self.intrinsics)
        rgb, depth_m = renderer.render(self.scene, _FLAGS_RGB)
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth_m)

    def render_depth(self, poses: np.ndarray, intrinsics: Intrinsics | None = None) -> np.ndarray:
        """z-depth (..., h, w) float32 of buildings and ground only (no targets)."""
        poses = self.check_poses(poses)
        intrinsics = intrinsics or self.intrinsics
        flat = poses.reshape(-1, 5)
        out = np.empty((len(flat), intrinsics.height_px, intrinsics.width_px), np.float32)
        for i, pose in enumerate(flat):  # one GL draw per view
            out[i] = self._depth(pose, intrinsics, {self._occluders: 0, self._ground: 0})
        return out.reshape(poses.shape[:-1] + out.shape[1:])

    # --- perception --------------------------------------------------------------------

    def detect(
        self,
        pose: np.ndarray,
        rng: np.random.Generator,
        detect_prob: float = 0.95,
        min_pixels: int = MIN_TARGET_PIXELS,
        intrinsics: Intrinsics | None = None,
    ) -> list[Detection]:
        """Targets seen from ``pose`` by :attr:`detect_rule` (see :mod:`activescout.sensing`)
        within :attr:`detection_range_m`, then a Bernoulli(``detect_prob``) draw. One
        uniform is drawn per target every call, so the stream does not depend on what
        is in view. ``min_pixels``: of the ``pixels`` rule; ``intrinsics``: of the
        occluder render of the ``point`` rule (default :attr:`visibility_intrinsics`,
        the renders that decide which cells are seen).

        A ``point`` or ``sprite`` detection is at the target's centre, where the
        reference's point sprite back-projects. The ``point`` rule's visibility is the
        test :meth:`visible_cells` applies to cell centres (by :attr:`visibility`), so it
        needs no render of its own; the ``sprite`` rule's is :meth:`sprite_visible`. A
        ``pixels`` detection's position is the mean of the target's back-projected
        pixels in a segmentation render."""
        if not 0.0 <= detect_prob <= 1.0:
            raise ValueError(f"detect_prob must be in [0, 1], got {detect_prob}")
        pose = self.check_poses(pose).reshape(5)
        n_targets = len(self.targets_m)
        if n_targets == 0:
            return []
        if self.detect_rule in ("point", "sprite"):
            draws = rng.random(n_targets) < detect_prob
            if self.detect_rule == "point":
                detectable = self.visible_points(pose, self.targets_m, intrinsics,
                                                 max_range_m=self.detection_range_m)
            else:
                detectable = self.sprite_visible(pose)
            return [Detection(int(i), self.targets_m[i].copy(), 0)
                    for i in np.flatnonzero(detectable & draws)]
        seg_map = {self._city: 0}
        seg_map.update(
            {node: _seg_colour(i) for i, node in enumerate(self._target_nodes[:n_targets])}
        )
        renderer = self._aim(pose, self.intrinsics)
        seg, depth_m = renderer.render(self.scene, _FLAGS_SEG, seg_map)
        ids = seg[..., 0].astype(np.int64) + 256 * seg[..., 1].astype(np.int64) - 1
        hit = ids >= 0
        pixel_ids = ids[hit]
        counts = np.bincount(pixel_ids, minlength=n_targets)
        origins, directions = world_rays(pose, self.intrinsics)
        points = origins[hit] + depth_m[hit][:, None] * directions[hit]
        sums = np.stack([np.bincount(pixel_ids, points[:, k], n_targets) for k in range(3)], 1)
        draws = rng.random(n_targets) < detect_prob
        in_range = within_range(self.targets_m, pose, self.detection_range_m)
        detected = np.flatnonzero((counts >= min_pixels) & in_range & draws)
        return [
            Detection(int(i), sums[i] / counts[i] if counts[i] else self.targets_m[i].copy(),
                      int(counts[i]))
            for i in detected
        ]

    def sprite_visible(self, pose: np.ndarray, size_px: int = SPRITE_PX) -> np.ndarray:
        """(T,) bool: the targets the ``sprite`` rule can detect from one pose
        (:meth:`sprite_points_visible` of their centres)."""
        return self.sprite_points_visible(pose, self.targets_m, size_px)

    def sprite_cells(self, poses: np.ndarray, size_px: int = SPRITE_PX,
                     n_yaws: int = 1) -> np.ndarray:
        """(..., N) bool over ``city.grid`` cells for poses (..., 5): the free cells where
        a target would be detectable by the ``sprite`` rule from any of ``n_yaws``
        headings of a yaw turn at the pose (1: the pose itself), the likelihood of
        ``filter_sees = "sprite"`` and, over a turn, ``planner_sees = "sprite"``. Over
        the height field one kernel call (:meth:`HeightFieldVisibility.sprite_visible`);
        by render, :meth:`sprite_points_visible` view by view."""
        poses = self.check_poses(poses)
        free = ~self.city.grid.inside_building
        turned = yaw_turn(poses, int(n_yaws)).reshape(-1, int(n_yaws), 5)
        out = np.zeros((len(turned), len(free)), dtype=bool)
        points_m = self.cell_points_m[free]
        if self.visibility == "heightfield":
            out[:, free] = self._heightfield.sprite_visible(
                turned, points_m, self.intrinsics, size_px, self.detection_range_m,
                DEFAULT_TOLERANCE_M)
        else:
            for i, headings in enumerate(turned):  # one render per view; cells vectorised
                out[i, free] = np.any([self.sprite_points_visible(pose, points_m, size_px)
                                       for pose in headings], axis=0)
        return out.reshape(poses.shape[:-1] + (len(free),))

    def sprite_points_visible(self, pose: np.ndarray, points_m: np.ndarray,
                              size_px: int = SPRITE_PX) -> np.ndarray:
        """(M,) bool: points whose ``size_px`` point sprite at :attr:`intrinsics` the
        sensor would see from one pose. The centre is within the detection range and in
        the image (OpenGL drops a point whose vertex is clipped), and some pixel of the
        sprite is in the image and in line of sight
        (:func:`~activescout.sim.visibility.sprite_points`)."""
        pose = self.check_poses(pose).reshape(5)
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        centre_in, *_ = in_view(points_m, pose, self.intrinsics)
        centre_in &= within_range(points_m, pose, self.detection_range_m)
        visible = np.zeros(len(points_m), dtype=bool)
        if centre_in.any():
            fragments = sprite_points(points_m[centre_in], pose, self.intrinsics, size_px)
            seen = self.visible_points(pose, fragments.reshape(-1, 3), self.intrinsics)
            visible[centre_in] = seen.reshape(len(fragments), -1).any(axis=1)
        return visible

    def visible_cells(
        self,
        poses: np.ndarray,
        intrinsics: Intrinsics | None = None,
        tolerance_m: float = DEFAULT_TOLERANCE_M,
        max_range_m: float = np.inf,
        method: str | None = None,
    ) -> np.ndarray:
        """(..., N) bool over ``city.grid`` cells for poses (..., 5): the cell centre at
        the target altitude is in the image and not behind a building.

        ``method`` (default :attr:`visibility`): "heightfield" walks the segment from the
        camera to the cell over the city's height field (a building closer than
        ``tolerance_m`` to the cell does not hide it); "render" renders buildings only
        at ``intrinsics`` and compares z-depths (the cell is hidden when its z-depth
        exceeds the building depth at its pixel + ``tolerance_m``; no building there:
        visible). The ground cannot hide a point above it: both leave it out, which
        also keeps the coarse pixels of an oblique street from masking cells standing
        just above it. ``intrinsics`` (default :attr:`visibility_intrinsics`) give the
        field of view, and for "render" the resolution. ``max_range_m`` (e.g.
        :attr:`detection_range_m`) also drops cells farther away.
        """
        return self.visible_points(poses, self.cell_points_m, intrinsics, tolerance_m,
                                   max_range_m, method)

    def visible_points(
        self,
        poses: np.ndarray,
        points_m: np.ndarray,
        intrinsics: Intrinsics | None = None,
        tolerance_m: float = DEFAULT_TOLERANCE_M,
        max_range_m: float = np.inf,
        method: str | None = None,
    ) -> np.ndarray:
        """(..., M) bool for poses (..., 5) and points (M, 3): the test of
        :meth:`visible_cells` for any points (a target's centre, say)."""
        poses = self.check_poses(poses)
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        intrinsics = intrinsics or self.visibility_intrinsics
        flat = poses.reshape(-1, 5)
        if _check_method(method or self.visibility) == "heightfield":
            out = self._heightfield.visible(
                flat[:, None], points_m, intrinsics, max_range_m, tolerance_m)
            return out.reshape(poses.shape[:-1] + out.shape[1:])
        out = np.empty((len(flat), len(points_m)), dtype=bool)
        for i, pose in enumerate(flat):  # one GL draw per view; points are vectorised
            depth_m = self._depth(pose, intrinsics, {self._occluders: 0})
            out[i] = visible_in_depth(depth_m, pose, intrinsics, points_m, tolerance_m)
            if np.isfinite(max_range_m):
                out[i] &= within_range(points_m, pose, max_range_m)
        return out.reshape(poses.shape[:-1] + out.shape[1:])

    def visible_cells_turn(
        self,
        poses: np.ndarray,
        n_yaws: int = 4,
        intrinsics: Intrinsics | None = None,
        tolerance_m: float = DEFAULT_TOLERANCE_M,
        max_range_m: float = np.inf,
        method: str | None = None,
    ) -> np.ndarray:
        """(..., N) bool: cells seen from any of ``n_yaws`` headings of a full yaw turn at
        each pose (``camera.yaw_turn``), the visibility of a planning candidate. The
        height field's line of sight is computed once per position for all headings."""
        if int(n_yaws) < 1:
            raise ValueError(f"n_yaws must be at least 1, got {n_yaws}")
        poses = self.check_poses(poses)
        turned = yaw_turn(poses, int(n_yaws))
        if _check_method(method or self.visibility) == "heightfield":
            out = self._heightfield.visible(
                turned.reshape(-1, int(n_yaws), 5), self.cell_points_m,
                intrinsics or self.visibility_intrinsics, max_range_m, tolerance_m)
            return out.reshape(poses.shape[:-1] + out.shape[1:])
        return self.visible_cells(
            turned, intrinsics, tolerance_m, max_range_m, method="render").any(axis=-2)

    # --- free space (ground truth) -----------------------------------------------------

    def is_free(self, points_m: np.ndarray, clearance_m: float = 0.0) -> np.ndarray:
        return self.city.is_free(points_m, clearance_m)

    def segment_free(
        self, start_m: np.ndarray, end_m: np.ndarray, step_m: float = 1.0, clearance_m: float = 0.0
    ) -> np.ndarray:
        return self.city.segment_free(start_m, end_m, step_m, clearance_m)

    def check_poses(self, poses: np.ndarray) -> np.ndarray:
        """Poses (..., 5) as floats, or InvalidPoseError naming the first bad one."""
        try:
            poses = validate_pose(poses)
        except ValueError as exc:
            raise InvalidPoseError(str(exc)) from None
        flat = poses.reshape(-1, 5)
        below = flat[:, 2] <= 0.0
        inside = self.city.inside_building(flat[:, :3])
        for bad, why in (
            (below, "is at or below the ground (z <= 0)"),
            (inside, "is inside a building"),
        ):
            if np.any(bad):
                x, y, z = flat[np.argmax(bad), :3]
                raise InvalidPoseError(
                    f"camera position ({x:.1f}, {y:.1f}, {z:.1f}) m {why}; choose a free "
                    f"position (above the ground and the rooftops)"
                )
        return poses

    # --- internals ---------------------------------------------------------------------

    def _aim(self, pose: np.ndarray, intrinsics: Intrinsics) -> pyrender.OffscreenRenderer:
        camera = self._camera
        camera.fx = camera.fy = intrinsics.focal_px
        camera.cx, camera.cy = intrinsics.cx_px, intrinsics.cy_px
        self.scene.set_pose(self._camera_node, pose_to_matrix(pose))
        return shared_renderer(intrinsics.width_px, intrinsics.height_px)

    def _depth(self, pose: np.ndarray, intrinsics: Intrinsics, seg_map: dict) -> np.ndarray:
        """z-depth of the nodes in ``seg_map`` alone: a segmentation pass draws only those,
        so targets (and, for visibility, the ground) are left out without touching them;
        hidden ones (the depth-only meshes) are shown for the pass."""
        renderer = self._aim(pose, intrinsics)
        hidden = [node for node in seg_map if not node.mesh.is_visible]
        for node in hidden:
            node.mesh.is_visible = True
        try:
            _, depth_m = renderer.render(self.scene, _FLAGS_SEG, seg_map)
        finally:
            for node in hidden:
                node.mesh.is_visible = False
        return depth_m


def _check_method(method: str) -> str:
    if method not in VISIBILITY_METHODS:
        raise UserError(
            f"unknown visibility method {method!r}; choose one of {', '.join(VISIBILITY_METHODS)}")
    return method


def _mesh(meshes) -> pyrender.Mesh:
    """A trimesh, or a list of them (one primitive each, drawn in that order)."""
    return pyrender.Mesh.from_trimesh(meshes, smooth=False)


def _occluder_mesh(buildings) -> pyrender.Mesh:
    """The buildings as an indexed mesh with shared vertices and no colours."""
    shared = trimesh.Trimesh(buildings.vertices, buildings.faces, process=False)
    shared.merge_vertices()
    return pyrender.Mesh.from_trimesh(shared, smooth=True)


def _seg_colour(index: int) -> tuple[int, int, int]:
    """Target ``index`` as a segmentation colour (index + 1 in R + 256 G; 0 is 'none')."""
    code = index + 1
    return (code % 256, code // 256, 0)


__all__ = [
    "DETECT_RULES",
    "SKY_DEPTH_M",
    "VISIBILITY_METHODS",
    "Detection",
    "InvalidPoseError",
    "World",
    "sensing_ranges_m",
]
