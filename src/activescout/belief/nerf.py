"""`NerfBelief`: the scout knows only what its online NeRF ensemble learned.

- Views are scored by the scene predictive information of the ensemble's renders at
  a low resolution (:mod:`activescout.belief.information`).
- A filter cell is visible from a pose when it is in the field of view of the yaw turn,
  within detection range, and the segment from the camera to it crosses no solid voxel
  of the NeRF's occupancy grid (the paper: "if any voxel along this ray has a NeRF
  volume density above a threshold, the particle is unobservable"). Two ways to test
  the segment (``visibility``): ``heightfield`` (default) collapses the solid voxels into
  a height field, the top of each (x, y) column's highest solid voxel, and walks it
  with the simulator's kernel (:mod:`activescout.sim.heightfield`): exact per column and
  tens of times cheaper; ``render`` (the reference) samples each segment every half
  voxel through the 3-D grid, where space under a solid voxel that no camera saw
  below stays clear. Both stop two voxels short of the cell. What hides a cell
  (``occluders``) is the voxels holding an observed surface (depth is observed, so the
  grid knows where surfaces are), closed by one voxel (``closed``, default: grown by
  one, then shrunk by one) to fill the gaps between surface samples at range without
  moving any surface outwards; ``dilated`` grows them by one voxel,
  which widens every wall and the ground by a 4 m voxel: it hid most of a street from
  a view along it, and a cell beyond ~8 x the camera's height above the targets (the
  segment's last 8 m must clear a ground 1 voxel thick); on philly_cc's final grid of a
  nerf-mi run it saw 51 % of what the true map sees within 250 m and 23 % at 500-750 m,
  the closed surface 83 % and 63 %, seeing through something real on 1 % of the pairs
  within 250 m (docs/nerf_visibility.py; docs/results.md, "The NeRF's visibility
  against the truth"). The
  field's own density estimate is *not* used here: an online NeRF grows floaters in
  free space that its depth loss does not see (after 300 steps on the test scene, a
  tenth of the seen free voxels were above 5 /m), and they would hide most cells;
  with surfaces only, visibility agrees with the ground truth on nearly every cell in
  front of the cameras (tests/test_nerf_scout.py). Space no camera has seen is not solid.
- Free space for planning is the complement of the surface grown by one voxel (a
  margin to fly by), below the altitude cap and above ground; the simulator still
  stops the scout at real walls.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from activescout.belief.base import SceneBelief
from activescout.belief.information import scene_information_terms
from activescout.camera import Intrinsics, yaw_turn
from activescout.errors import UserError
from activescout.maps.grid import FilterGrid
from activescout.maps.scene import SceneParams
from activescout.nerf import NerfEnsemble, NonFiniteLossError
from activescout.sensing import (
    DEFAULT_VISIBILITY,
    NERF_GROUNDS,
    NERF_OCCLUDERS,
    VISIBILITY_METHODS,
)
from activescout.sim.heightfield import ColumnTops, HeightFieldVisibility
from activescout.sim.visibility import in_view, within_range

#: Particles closer than this share one occlusion test (their yaw-turn FOV stays exact):
#: ten particles of a candidate scatter ~10 m, far below the scale of what occludes.
OCCLUSION_SNAP_M = 20.0
CLEARANCE_M = 5.0
SEGMENT_CHUNK = 1 << 21  # samples per chunk of the occlusion march (memory bound)
MAX_OCCUPIED_POINTS = 50_000  # per recorded snapshot of the occupancy grid
CHECKPOINT = "nerf.pt"
#: pixels per image of the PSNR after each phase (the 20 newest images, a seeded random
#: subset of each; ``EpisodeConfig.psnr_pixels``). On philly_cc (cpu-fast, 60 images,
#: three seeds of the subsets) the mean came out 18.57 dB at 256 pixels (spread 0.34 dB),
#: 18.60 at 1024 (0.16) and 18.61 at 4096 (0.05), at a quarter of 1024's rendering
PSNR_PIXELS = 256


class NerfBelief(SceneBelief):
    name = "nerf"
    needs_images = True
    metric_names = ("loss", "psnr_db", "train_s", "eval_s", "images")

    def __init__(
        self,
        nerf: NerfEnsemble,
        scene: SceneParams,
        grid: FilterGrid,
        steps_per_phase: int,
        scoring_intrinsics: Intrinsics,
        n_yaws: int = 4,
        psnr_views: int = 20,
        snapshot_intrinsics: Intrinsics | None = None,
        detection_range_m: float = np.inf,
        visibility: str = DEFAULT_VISIBILITY,
        psnr_pixels: int = PSNR_PIXELS,
        cell_altitude_m: float = 0.0,
        occluders: str = "closed",
        ground: str = "observed",
    ) -> None:
        if occluders not in NERF_OCCLUDERS:
            raise ValueError(f"unknown occluders {occluders!r}; choose one of "
                             f"{', '.join(NERF_OCCLUDERS)}")
        if ground not in NERF_GROUNDS:
            raise ValueError(f"unknown ground {ground!r}; choose one of {', '.join(NERF_GROUNDS)}")
        self.occluders, self.ground = occluders, ground
        self._bare_ground: tuple[torch.Tensor, torch.Tensor] | None = None
        if visibility not in VISIBILITY_METHODS:
            raise ValueError(f"unknown visibility {visibility!r}; choose one of "
                             f"{', '.join(VISIBILITY_METHODS)}")
        self.visibility = visibility
        self._columns: tuple[torch.Tensor, HeightFieldVisibility] | None = None
        self.nerf = nerf
        self.scene = scene
        self.steps_per_phase = int(steps_per_phase)
        self.scoring_intrinsics = scoring_intrinsics
        self.n_yaws = n_yaws
        self.psnr_views = psnr_views
        self.psnr_pixels = int(psnr_pixels)  # 0: no PSNR (NaN in the metrics)
        self.snapshot_intrinsics = snapshot_intrinsics or scoring_intrinsics
        self.detection_range_m = detection_range_m
        self.cell_points_m = grid.points_at(scene.cell_altitude(cell_altitude_m))

    # -- learning ---------------------------------------------------------------------
    def observe(self, rgb: np.ndarray, depth_m: np.ndarray, pose: np.ndarray) -> None:
        self.nerf.observe(rgb, depth_m, pose)

    def update(self) -> dict[str, float]:
        t0 = time.perf_counter()
        try:
            stats = self.nerf.train(self.steps_per_phase)
        except NonFiniteLossError as exc:
            raise UserError(
                f"NeRF training diverged ({exc}); the run stopped, its recording "
                "keeps every completed step"
            ) from exc
        train_s = time.perf_counter() - t0
        psnr_db = (self.nerf.psnr(self.psnr_views, pixels=self.psnr_pixels)
                   if self.psnr_pixels > 0 else float("nan"))
        return {
            "loss": float(stats.get("loss", np.nan)),
            "psnr_db": psnr_db,
            "train_s": train_s,
            "eval_s": time.perf_counter() - t0 - train_s,  # of the PSNR
            "images": float(self.nerf.n_images),
        }

    def snapshot(self, pose: np.ndarray) -> dict[str, np.ndarray]:
        """The ensemble-mean render at ``pose`` and (a sample of) the voxels the
        free-space test treats as solid."""
        view = self.nerf.render(pose, self.snapshot_intrinsics)
        rgb = (np.clip(view["rgb_mean"], 0, 1) * 255).astype(np.uint8)
        grid = self.nerf.occupancy
        solid = torch.nonzero(self._solid_grid()).squeeze(1)
        if len(solid) > MAX_OCCUPIED_POINTS:
            solid = solid[:: len(solid) // MAX_OCCUPIED_POINTS + 1]
        centres = (grid.lo + (grid.cell_ijk(solid) + 0.5) * grid.cell).cpu().numpy()
        return {"rgb": rgb, "depth_m": view["depth_mean"].astype(np.float32), "occupied_m": centres}

    def save(self, folder, prefix: str = "") -> None:
        self.nerf.save(Path(folder) / f"{prefix}{CHECKPOINT}", optimizer=False)

    # -- scene information --------------------------------------------------------------
    def scene_information(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        renders = self.nerf.render_batch(np.asarray(poses), self.scoring_intrinsics)
        members_first = {
            k: np.moveaxis(renders[k], 1, 0)
            for k in ("rgb", "rgb_var", "depth", "depth_var", "opacity")
        }
        return scene_information_terms(members_first)

    # -- visibility and free space ------------------------------------------------------
    def visible_cells_turn(self, poses: np.ndarray) -> np.ndarray:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 5)
        if self.visibility == "heightfield":
            return self._visible_over_columns(poses).astype(np.float64)
        in_fov = self._in_fov_turn(poses)
        snapped, which = np.unique(
            np.round(poses[:, :3] / OCCLUSION_SNAP_M), axis=0, return_inverse=True
        )
        which = which.ravel()
        # only the lines some pose of the snapped origin could see need marching
        wanted = np.zeros((len(snapped), in_fov.shape[1]), dtype=bool)
        np.logical_or.at(wanted, which, in_fov)
        clear = self.clear_lines(snapped * OCCLUSION_SNAP_M, self.cell_points_m, wanted)
        return (in_fov & clear[which]).astype(np.float64)

    def _visible_over_columns(self, poses: np.ndarray) -> np.ndarray:
        """(n, N) bool: the yaw turn's FOV, the range and line of sight over the solid
        grid's column tops, in one kernel call; the last two voxels do not hide a cell,
        as in :meth:`clear_lines`."""
        step_m = float(self.nerf.occupancy.cell.min())
        return self._column_visibility().visible(
            yaw_turn(poses, self.n_yaws), self.cell_points_m, self.scoring_intrinsics,
            max_range_m=self.detection_range_m, tolerance_m=2.0 * step_m)

    def _column_visibility(self) -> HeightFieldVisibility:
        """The kernel over the column tops of the occluding grid, rebuilt when the grid
        is (after new images)."""
        solid = self._occluding_grid()
        if self._columns is None or self._columns[0] is not solid:
            grid = self.nerf.occupancy
            lo, cell = grid.lo.cpu().numpy(), grid.cell.cpu().numpy()
            tops = ColumnTops((float(lo[0]), float(lo[1])), (float(cell[0]), float(cell[1])),
                              grid.column_tops_m(solid))
            self._columns = (solid, HeightFieldVisibility(tops))
        return self._columns[1]

    def _in_fov_turn(self, poses: np.ndarray) -> np.ndarray:
        turned = yaw_turn(poses, self.n_yaws)
        out = np.zeros((len(poses), len(self.cell_points_m)), dtype=bool)
        for i, views in enumerate(turned):  # a handful of poses; cells are vectorised
            for view in views:
                out[i] |= in_view(self.cell_points_m, view, self.scoring_intrinsics)[0]
            out[i] &= within_range(self.cell_points_m, views[0], self.detection_range_m)
        return out

    @torch.no_grad()
    def clear_lines(self, origins_m: np.ndarray, targets_m: np.ndarray,
                    wanted: np.ndarray | None = None) -> np.ndarray:
        """(O, T) bool: no occluding voxel (``occluders``) on the segment from each
        origin to each target, sampled every half voxel and stopping two voxels short of
        the target (a surface one voxel thick is then crossed by a sample but where the
        segment clips its corner). Only the pairs ``wanted`` (O, T) are marched; the
        others come back False."""
        grid = self.nerf.occupancy
        stop_m = 2.0 * float(grid.cell.min())
        step_m = 0.5 * float(grid.cell.min())
        if wanted is None:
            wanted = np.ones((len(origins_m), len(targets_m)), dtype=bool)
        pair_o, pair_t = np.nonzero(wanted)
        # both ends inside the (convex) box keep every sample inside it: march in voxel
        # units, so a sample's voxel is a floor and one multiply-add per axis
        lo_m, hi_m = grid.lo.cpu().numpy(), grid.hi.cpu().numpy()
        cell_m = grid.cell.cpu().numpy()
        inside = lambda p: (np.clip(p, lo_m, hi_m - 1e-3) - lo_m) / cell_m  # noqa: E731
        origins = torch.as_tensor(inside(origins_m), dtype=torch.float32, device=grid.device)
        targets = torch.as_tensor(inside(targets_m), dtype=torch.float32, device=grid.device)
        pair_o = torch.as_tensor(pair_o, device=grid.device)
        pair_t = torch.as_tensor(pair_t, device=grid.device)
        delta = targets[pair_t] - origins[pair_o]  # voxels
        length_m = (delta * grid.cell).norm(dim=-1)
        strides = torch.tensor([1, grid.dims[0], grid.dims[0] * grid.dims[1]],
                               dtype=torch.float32, device=grid.device)
        solid = self._occluding_grid()
        clear = torch.ones(len(pair_o), dtype=torch.bool, device=grid.device)
        if len(pair_o):
            n = int(torch.ceil(length_m.max() / step_m)) + 1
            t = (torch.arange(n, device=grid.device, dtype=torch.float32) + 0.5) * step_m
            chunk = max(1, SEGMENT_CHUNK // n)
            for lo in range(0, len(pair_o), chunk):  # memory bound, not a loop over lines
                sl = slice(lo, lo + chunk)
                keep = t[None, :] < (length_m[sl, None] - stop_m)
                frac = (t[None, :] / length_m[sl, None].clamp(min=1e-6)).clamp_(max=1.0)
                voxel = (origins[pair_o[sl], None] + frac[..., None] * delta[sl, None, :]).floor_()
                flat = (voxel @ strides).long()
                clear[sl] = ~(solid[flat] & keep).any(dim=1)
        out = np.zeros(wanted.shape, dtype=bool)
        out[wanted] = clear.cpu().numpy()
        return out

    def _solid_grid(self) -> torch.Tensor:
        # observed surfaces grown by one cell, cached by the grid until new images
        return self.nerf.occupancy.near_surface()

    def _occluding_grid(self) -> torch.Tensor:
        # what hides a cell (``occluders``), cached by the grid until new images
        grid = self.nerf.occupancy
        solid = grid.closed_surface() if self.occluders == "closed" else grid.near_surface()
        return self._without_bare_ground(solid) if self.ground == "known" else solid

    def _without_bare_ground(self, solid: torch.Tensor) -> torch.Tensor:
        """``solid`` less the ground layer (the voxels holding z = 0, and any below) of
        every column with nothing solid above it: the known ground hides nothing, while a
        building's lowest voxels stay. Cached until ``solid`` is rebuilt."""
        if self._bare_ground is None or self._bare_ground[0] is not solid:
            grid = self.nerf.occupancy
            nx, ny, nz = (int(d) for d in grid.dims)
            layer = grid.ground_layer
            column = solid.view(nz, ny, nx).clone()
            column[: layer + 1] &= column[layer + 1:].any(dim=0)
            self._bare_ground = (solid, column.view(-1))
        return self._bare_ground[1]

    def _solid_at(self, points_m: torch.Tensor) -> torch.Tensor:
        flat, inside = self.nerf.occupancy.cell_index(points_m)
        return self._solid_grid()[flat] & inside

    def is_free(self, points_m: np.ndarray) -> np.ndarray:
        points_m = np.asarray(points_m, dtype=np.float64)
        grid = self.nerf.occupancy
        pts = torch.as_tensor(points_m.reshape(-1, 3), dtype=torch.float32, device=grid.device)
        empty = (~self._solid_at(pts)).cpu().numpy().reshape(points_m.shape[:-1])
        z = points_m[..., 2]
        return empty & (z >= CLEARANCE_M) & (z <= self.scene.altitude_cap_m)
