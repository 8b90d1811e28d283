"""`NerfEnsemble`: the scout's online map, an ensemble of radiance fields trained on a
bootstrap resample of its RGB-D images each (the paper's Section III-A)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from activescout.camera import Intrinsics, validate_pose, world_rays
from activescout.errors import UserError
from activescout.nerf import grid_kernels
from activescout.nerf.buffer import ImageBuffer
from activescout.nerf.config import NerfConfig, get_profile
from activescout.nerf.field import Field
from activescout.nerf.mixture import add_mixture
from activescout.nerf.occupancy import OccupancyGrid
from activescout.nerf.sampler import occupied_intervals, ray_box
from activescout.nerf.trainer import Trainer

CHECKPOINT_VERSION = 1
#: rays whose transmittance is above this after a marching pass march on
TERMINATE_TRANSMITTANCE = 1e-3
MAX_PASSES = 4
#: points per chunk when marking the cells a camera has seen through
MARK_CHUNK_POINTS = 1 << 22
#: pieces evaluated per group before dead rays are dropped
EVAL_GROUP = 6


def resolve_device(device: str | torch.device) -> torch.device:
    try:
        dev = torch.device(device)
    except RuntimeError as exc:
        raise UserError(f"unknown device {device!r}; use cpu or cuda") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError("device cuda was asked for but torch sees no GPU "
                        "(torch.cuda.is_available() is False); use --device cpu")
    return dev


def city_scene_box(city) -> tuple[np.ndarray, np.ndarray]:
    """The NeRF's box for a `CityMap`: the mesh's ground extent, from just below the
    ground to above both the altitude cap and the tallest roof."""
    bounds = np.asarray(city.bounds_m, dtype=np.float64)
    top = max(float(city.scene.altitude_cap_m), float(bounds[1, 2])) + 10.0
    return (np.array([bounds[0, 0], bounds[0, 1], -2.0]),
            np.array([bounds[1, 0], bounds[1, 1], top]))


class NerfEnsemble:
    """Online NeRF ensemble over a scene box.

    ``observe`` appends an RGB-D image, ``train`` runs optimiser steps, ``render`` /
    ``render_batch`` synthesise views with per-member colour, depth, their variances and
    opacity, ``density`` and ``transmittance`` answer visibility questions.
    """

    def __init__(self, scene_box_m: tuple[Sequence[float], Sequence[float]],
                 config: NerfConfig | None = None, device: str | torch.device = "cpu",
                 seed: int = 0, map_name: str = "unknown") -> None:
        lo = np.asarray(scene_box_m[0], dtype=np.float64).reshape(-1)
        hi = np.asarray(scene_box_m[1], dtype=np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(np.r_[lo, hi])):
            raise UserError("scene_box_m must be two finite 3-vectors (lo, hi) in metres")
        if np.any(hi <= lo):
            raise UserError(f"scene box is empty: lo {lo.tolist()} must be below hi {hi.tolist()}")
        self.cfg = config if config is not None else get_profile("cpu-fast")
        self.device = resolve_device(device)
        self.lo_m, self.hi_m = lo, hi
        self.map_name = map_name
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        seeds = self.rng.integers(0, 2**62, size=self.cfg.members + 1)
        self.fields = nn.ModuleList(
            Field(lo, hi, self.cfg.encoding, self.cfg.field,
                  torch.Generator().manual_seed(int(s)), bf16=self.cfg.trainer.bf16)
            for s in seeds[:-1]
        ).to(self.device)
        self.generator = torch.Generator().manual_seed(int(seeds[-1]))
        sc = self.cfg.sampler
        self.occupancy = OccupancyGrid(lo, hi, sc.occ_cell_m, sc.occ_coarse_factor,
                                       sc.occ_threshold, sc.occ_decay, self.device)
        self.trainer = Trainer(self.fields, self.occupancy, self.cfg, self.generator,
                               self.device)
        self.buffer: ImageBuffer | None = None

    @property
    def members(self) -> int:
        return len(self.fields)

    @property
    def n_images(self) -> int:
        return 0 if self.buffer is None else self.buffer.n

    # --- data --------------------------------------------------------------------------
    def observe(self, rgb: np.ndarray, depth_m: np.ndarray, pose: np.ndarray,
                intrinsics: Intrinsics | None = None) -> None:
        """Append one image: rgb uint8 (H, W, 3), z-depth metres (H, W) with 0 = sky, and
        the 5-D pose it was taken from (activescout.camera convention)."""
        rgb = self._check_rgb(rgb)
        depth_m = np.asarray(depth_m)
        if depth_m.shape != rgb.shape[:2]:
            raise UserError(f"depth image has shape {depth_m.shape}, the RGB image "
                            f"{rgb.shape[:2]}; give one z-depth per pixel")
        if not np.all(np.isfinite(depth_m)) or np.any(depth_m < 0):
            raise UserError("depth image holds NaN, infinity or negative values; give z-depth "
                            "in metres with 0 for sky")
        pose = self._check_pose(pose)
        height, width = rgb.shape[:2]
        intrinsics = intrinsics or (self.buffer.intrinsics if self.buffer is not None
                                    else Intrinsics(width, height, self.cfg.hfov_deg))
        if (intrinsics.width_px, intrinsics.height_px) != (width, height):
            raise UserError(f"image is {width} x {height} px but the intrinsics say "
                            f"{intrinsics.width_px} x {intrinsics.height_px}")
        if self.buffer is None:
            self.buffer = ImageBuffer(intrinsics, self.members, self.device)
        elif intrinsics != self.buffer.intrinsics:
            raise UserError(f"all images of one NeRF share one camera; got {intrinsics}, "
                            f"the buffer holds {self.buffer.intrinsics}")
        sky = depth_m <= 0
        if self.buffer.n == 0 and sky.any():
            self._init_background(rgb[sky].mean(0) / 255.0)
        counts = self.rng.poisson(1.0, size=self.members)
        self.buffer.append(rgb, depth_m.astype(np.float32), pose, counts)
        self._mark_seen(depth_m.astype(np.float32), pose, intrinsics)

    @torch.no_grad()
    def _init_background(self, rgb01: np.ndarray) -> None:
        """Start each member's sky colour at the observed one (it is then learned)."""
        p = np.clip(rgb01, 0.02, 0.98)
        for f in self.fields:
            f.background.copy_(torch.as_tensor(np.log(p / (1 - p)), dtype=torch.float32))

    def _check_rgb(self, rgb: np.ndarray) -> np.ndarray:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise UserError(f"an RGB image has shape (H, W, 3), got {rgb.shape}")
        if rgb.dtype != np.uint8:
            if not np.all(np.isfinite(rgb)):
                raise UserError("RGB image holds NaN or infinity; give uint8 colours")
            if rgb.min() < 0 or rgb.max() > 1:
                raise UserError("a float RGB image must be in [0, 1]; or give uint8")
            rgb = np.round(rgb * 255).astype(np.uint8)
        return rgb

    def _check_pose(self, pose: np.ndarray) -> np.ndarray:
        try:
            pose = validate_pose(pose)
        except ValueError as exc:
            raise UserError(str(exc)) from exc
        xyz = pose[..., :3]
        outside = np.any((xyz < self.lo_m) | (xyz > self.hi_m), axis=-1)
        if np.any(outside):
            bad = np.atleast_2d(xyz)[np.atleast_1d(outside)][0]
            raise UserError(f"pose position {np.round(bad, 1).tolist()} m is outside the NeRF's "
                            f"scene box {np.round(self.lo_m, 1).tolist()} .. "
                            f"{np.round(self.hi_m, 1).tolist()}; fly inside the map")
        return pose

    @torch.no_grad()
    def _mark_seen(self, depth_m: np.ndarray, pose: np.ndarray, intr: Intrinsics) -> None:
        """Mark the cells this image's rays crossed (up to just before the surface) as
        seen, one point per cell length, and the cells of its surface points as surface.

        Every surface point is marked (visibility and free space rest on them), but only
        a lattice of about ``occ_mark_rays_px`` rays per image side marches the free
        space (every 4th pixel at 320 px: 16x fewer points), from a random pixel offset
        per image: the scout's consecutive images overlap almost
        entirely, so the offsets fill the gaps one lattice would leave at long range,
        and the grid's one-cell closure fills the rest (tests/test_nerf_scout.py)."""
        stride = max(1, round(max(intr.width_px, intr.height_px)
                              / self.cfg.sampler.occ_mark_rays_px))
        oy, ox = self.rng.integers(0, stride, size=2)
        o, d = world_rays(pose, intr)
        hit = depth_m > 0
        surface = o[0, 0] + depth_m[hit, None] * d[hit]  # one origin: o[hit]'s values
        o, d, depth = (a[oy::stride, ox::stride] for a in (o, d, depth_m))
        o, d = self._tensor(o.reshape(-1, 3)), self._tensor(d.reshape(-1, 3))
        depth = self._tensor(depth.reshape(-1))
        _, t_far = ray_box(o, d, self.occupancy.lo, self.occupancy.hi)
        dn = d.norm(dim=-1)
        cell = float(self.occupancy.cell.min())
        end = torch.where(depth > 0, depth - 1.5 * cell / dn, t_far)
        step = cell / dn
        n = int(torch.clamp(end / step, min=0).max().ceil()) + 1
        no_points = torch.zeros(0, 3, device=self.device)
        grid = self.occupancy
        if grid_kernels.applies(o, grid.seen):  # one loop per ray, the same cells
            grid_kernels.mark_free(grid.seen, o, d, step, end, n, grid.lo, grid.cell,
                                   grid.dims)
        else:
            chunk = max(1, MARK_CHUNK_POINTS // max(n, 1))
            for i in range(0, len(o), chunk):  # memory bound, not a loop over rays
                sl = slice(i, i + chunk)
                t = step[sl, None] * (torch.arange(n, device=self.device) + 0.5)
                pts = o[sl, None] + t[..., None] * d[sl, None]
                grid.mark(pts[t < end[sl, None]], no_points)
        grid.mark(no_points, self._tensor(surface))

    def _tensor(self, array: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(array), dtype=torch.float32,
                               device=self.device)

    # --- training ----------------------------------------------------------------------
    def train(self, steps: int) -> dict[str, float]:
        """Run ``steps`` optimiser steps (one bootstrap batch per member each)."""
        if self.buffer is None or self.buffer.n == 0:
            raise UserError("the NeRF has no images yet; call observe(rgb, depth, pose) first")
        if int(steps) < 0:
            raise UserError(f"steps must be >= 0, got {steps}")
        self.fields.train()
        stats = self.trainer.train(self.buffer, int(steps))
        self.trainer.update_occupancy()
        stats["images"] = self.buffer.n
        return stats

    # --- queries -----------------------------------------------------------------------
    def _intrinsics(self, intrinsics: Intrinsics | None) -> Intrinsics:
        if intrinsics is not None:
            return intrinsics
        if self.buffer is not None:
            return self.buffer.intrinsics
        return Intrinsics(self.cfg.image_px, self.cfg.image_px, self.cfg.hfov_deg)

    def render(self, pose: np.ndarray, intrinsics: Intrinsics | None = None
               ) -> dict[str, np.ndarray]:
        """Render one view. Per member (K first): ``rgb`` (K, H, W, 3), ``depth`` (K, H, W)
        z-depth metres (0 = sky), ``rgb_var`` (K, H, W, 3), ``depth_var`` (K, H, W) m^2,
        ``opacity`` (K, H, W); mixture: ``rgb_mean``, ``rgb_mix_var``, ``depth_mean``,
        ``depth_mix_var``, ``opacity_mean`` (no K axis)."""
        out = self.render_batch(np.asarray(pose, dtype=np.float64)[None], intrinsics)
        return {key: value[0] for key, value in out.items()}

    def render_batch(self, poses: np.ndarray, intrinsics: Intrinsics | None = None
                     ) -> dict[str, np.ndarray]:
        """Render many views at once (for scoring candidate poses at low resolution):
        arrays (P, K, H, W, ...) per member and (P, H, W, ...) for the mixture."""
        poses = self._check_pose(np.atleast_2d(poses))
        intr = self._intrinsics(intrinsics)
        h, w = intr.height_px, intr.width_px
        rays = [world_rays(p, intr) for p in poses]
        o = np.concatenate([r[0].reshape(-1, 3) for r in rays])
        d = np.concatenate([r[1].reshape(-1, 3) for r in rays])
        out = self._render_rays(torch.as_tensor(o, dtype=torch.float32, device=self.device),
                                torch.as_tensor(d, dtype=torch.float32, device=self.device))
        n_p, k = len(poses), self.members
        result = {}
        for key, value in out.items():
            arr = value.cpu().numpy().reshape(k, n_p, h, w, *value.shape[2:])
            result[key] = np.moveaxis(arr, 0, 1)
        return add_mixture(result, member_axis=1)

    @torch.no_grad()
    def _render_rays(self, o: torch.Tensor, d: torch.Tensor) -> dict[str, torch.Tensor]:
        self.fields.eval()
        chunk = self.cfg.sampler.render_chunk_rays
        parts = [self._march(o[i:i + chunk], d[i:i + chunk], t_end=None)
                 for i in range(0, len(o), chunk)]
        return {key: torch.cat([p[key] for p in parts], dim=1) for key in parts[0]}

    def _march(self, o: torch.Tensor, d: torch.Tensor, t_end: torch.Tensor | None
               ) -> dict[str, torch.Tensor]:
        """March rays through the occupancy grid in passes (each keeps the first occupied
        pieces), until every ray's transmittance is spent or it leaves the box; composite
        the colour, depth and variance moments of every member on the way."""
        sc = self.cfg.sampler
        k, r = self.members, len(o)
        dn = d.norm(dim=-1)
        t_near, t_far = ray_box(o, d, self.occupancy.lo, self.occupancy.hi)
        t_near = torch.maximum(t_near, sc.near_m / dn)
        if t_end is not None:
            t_far = torch.minimum(t_far, t_end)
        trans = torch.ones(k, r, device=o.device)
        sw = torch.zeros(k, r, device=o.device)
        swc = torch.zeros(k, r, 3, device=o.device)
        swc2 = torch.zeros(k, r, 3, device=o.device)
        swt = torch.zeros(k, r, device=o.device, dtype=torch.float64)
        swt2 = torch.zeros(k, r, device=o.device, dtype=torch.float64)
        # per member, views of its rows of the sums: members are composited at once
        sums = [(trans[m], sw[m], swc[m], swc2[m], swt[m], swt2[m]) for m in range(k)]
        active = torch.nonzero(t_near < t_far).squeeze(1)
        start = t_near.clone()
        for _ in range(MAX_PASSES):
            if len(active) == 0:
                break
            oa, da = o[active], d[active]
            t_lo, t_hi, valid, resume = occupied_intervals(oa, da, start[active],
                                                           t_far[active], self.occupancy, sc)
            # evaluate the pieces a few at a time, dropping rays whose transmittance is
            # spent (early termination: most pieces past a surface are never evaluated)
            group = EVAL_GROUP
            for g0 in range(0, t_lo.shape[1], group):
                cols = slice(g0, g0 + group)
                live = (trans[:, active].amax(0) > TERMINATE_TRANSMITTANCE) & valid[:, cols].any(1)
                rows = torch.nonzero(live).squeeze(1)
                if len(rows) == 0:
                    break
                ray = active[rows]
                lo, hi, ok = t_lo[rows, cols], t_hi[rows, cols], valid[rows, cols]
                t_mid = 0.5 * (lo + hi)
                pts = (o[ray, None] + t_mid[..., None] * d[ray, None])[ok]
                delta_m = (hi - lo) * dn[ray, None]
                piece = (ray, pts, ok, delta_m, t_mid)
                self.trainer.members.map(_composite_member, (
                    (field, piece, member_sums)
                    for field, member_sums in zip(self.fields, sums, strict=True)))
            # rays whose piece lists were full march on from where they stopped
            start[active] = resume
            alive = (resume < t_far[active]) & (
                trans[:, active].amax(0) > TERMINATE_TRANSMITTANCE)
            active = active[alive]
        bg = torch.stack([f.background_rgb() for f in self.fields])[:, None]  # (K, 1, 3)
        rgb = swc + trans[..., None] * bg
        depth = swt
        return {
            "rgb": rgb.clamp(0, 1),
            "depth": depth.float(),
            "rgb_var": (swc2 + trans[..., None] * bg**2 - rgb**2).clamp(min=0),
            "depth_var": (swt2 - depth**2).clamp(min=0).float(),
            "opacity": sw,
        }

    @torch.no_grad()
    def density(self, points: np.ndarray | torch.Tensor, reduce: str | None = None
                ) -> np.ndarray | torch.Tensor:
        """Density (1/m) at points (n, 3): (K, n) per member, or (n,) with reduce="mean"
        or "max". Returns the type it was given (numpy or torch)."""
        as_numpy = not isinstance(points, torch.Tensor)
        pts = torch.as_tensor(np.asarray(points) if as_numpy else points,
                              dtype=torch.float32).to(self.device).reshape(-1, 3)
        self.fields.eval()
        chunk = 1 << 18
        sigma = torch.cat([
            torch.stack(self.trainer.members.map(
                Field.density, ((f, pts[i:i + chunk]) for f in self.fields)))
            for i in range(0, len(pts), chunk)
        ], dim=1) if len(pts) else torch.zeros(self.members, 0, device=self.device)
        inside = ((pts >= self.occupancy.lo) & (pts <= self.occupancy.hi)).all(-1)
        sigma = sigma * inside
        if reduce == "mean":
            sigma = sigma.mean(0)
        elif reduce == "max":
            sigma = sigma.amax(0)
        elif reduce is not None:
            raise ValueError(f"reduce must be None, 'mean' or 'max', got {reduce!r}")
        return sigma.cpu().numpy() if as_numpy else sigma

    @torch.no_grad()
    def transmittance(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(K, n) transmittance ``exp(-integral of density)`` along each segment origin ->
        target (both (n, 3) or broadcastable, metres): ~1 through open air, ~0 through
        a building."""
        origins, targets = np.broadcast_arrays(np.asarray(origins, dtype=np.float64),
                                               np.asarray(targets, dtype=np.float64))
        o = torch.as_tensor(origins.reshape(-1, 3), dtype=torch.float32, device=self.device)
        d = torch.as_tensor((targets - origins).reshape(-1, 3), dtype=torch.float32,
                            device=self.device)
        self.fields.eval()
        out = []
        chunk = self.cfg.sampler.render_chunk_rays
        for i in range(0, len(o), chunk):
            oc, dc = o[i:i + chunk], d[i:i + chunk]
            # zero-length segments: nothing in between
            dc = torch.where(dc.norm(dim=-1, keepdim=True) < 1e-6,
                             torch.full_like(dc, 1e-6), dc)
            res = self._march(oc, dc, t_end=torch.ones(len(oc), device=self.device))
            out.append(1.0 - res["opacity"])
        if not out:
            return np.ones((self.members, 0))
        return torch.cat(out, dim=1).clamp(0, 1).cpu().numpy()

    def psnr(self, views: int | Sequence[tuple[np.ndarray, np.ndarray]] = 20,
             pixels: int | None = None) -> float:
        """Mean PSNR (dB) of the ensemble-mean colour against the true images: ``views`` is
        a list of (rgb uint8, pose), or a number n for the n most recent observed images
        (the paper's Figure 7 metric uses the 20 most recent). With ``pixels``, each of
        the n most recent images is scored on that many of its pixels, drawn at random
        (the same ones for the same buffer): an unbiased estimate of its error at a
        fraction of the cost of rendering it whole, which an episode pays every phase."""
        if pixels is not None and isinstance(views, int | np.integer):
            return self._psnr_sampled(int(views), int(pixels))
        pairs = self._views(views)
        values = []
        for rgb, pose in pairs:
            intr = Intrinsics(rgb.shape[1], rgb.shape[0], self._intrinsics(None).hfov_deg)
            pred = self.render(pose, intr)["rgb_mean"]
            values.append(psnr_db(pred, rgb.astype(np.float32) / 255.0))
        return float(np.mean(values))

    def _psnr_sampled(self, n_views: int, pixels: int) -> float:
        self._require_images()
        b = self.buffer
        images = torch.arange(max(0, b.n - n_views), b.n, device=self.device)
        # its own generator: evaluating must not change what training draws next
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + b.n)
        pixel = torch.randint(b.pixels, (len(images), pixels), generator=gen).to(self.device)
        image = images[:, None].expand(-1, pixels).reshape(-1)
        o, d = b.rays(image, pixel.reshape(-1))
        pred = self._render_rays(o, d)["rgb"].mean(0).view(len(images), pixels, 3)
        true = b.rgb.view(-1, 3)[image * b.pixels + pixel.reshape(-1)].float() / 255.0
        mse = ((pred - true.view(len(images), pixels, 3)) ** 2).mean(dim=(1, 2))
        return float((10.0 * torch.log10(1.0 / mse.clamp(min=1e-10))).mean())

    def _require_images(self) -> None:
        if self.buffer is None or self.buffer.n == 0:
            raise UserError("no observed images to evaluate; call observe() first")

    def _views(self, views) -> list[tuple[np.ndarray, np.ndarray]]:
        if isinstance(views, int | np.integer):
            self._require_images()
            b = self.buffer
            idx = range(max(0, b.n - int(views)), b.n)
            h, w = b.intrinsics.height_px, b.intrinsics.width_px
            return [(b.rgb[i].cpu().numpy().reshape(h, w, 3), b.poses[i]) for i in idx]
        pairs = [(self._check_rgb(rgb), pose) for rgb, pose in views]
        if not pairs:
            raise UserError("no views to evaluate PSNR on")
        return pairs

    # --- checkpoints -------------------------------------------------------------------
    def save(self, path: str | Path, images: bool = False, optimizer: bool = True) -> Path:
        """Write a checkpoint (model, occupancy, optimiser, bootstrap state; the image
        buffer too with ``images=True``) atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            "format": "activescout-nerf",
            "version": CHECKPOINT_VERSION,
            "map_name": self.map_name,
            "config": self.cfg.to_dict(),
            "box": (self.lo_m.tolist(), self.hi_m.tolist()),
            "seed": self.seed,
            "fields": self.fields.state_dict(),
            "occupancy": self.occupancy.state_dict(),
            # Adam's moments double the file; without them a loaded model trains on
            # from fresh moments (what a run folder's final model needs)
            "optimizer": self.trainer.optimizer.state_dict() if optimizer else None,
            "trainer": {"step_count": self.trainer.step_count, "rgb_ema": self.trainer.rgb_ema,
                        "depth_ema": self.trainer.depth_ema},
            "buffer": None if self.buffer is None else self.buffer.state_dict(images),
            "rng": self.rng.bit_generator.state,
            "generator": self.generator.get_state(),
        }
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        torch.save(state, tmp)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path, map_name: str, device: str | torch.device = "cpu"
             ) -> NerfEnsemble:
        """Load a checkpoint; refuses one written for another map or format version."""
        path = Path(path)
        if not path.exists():
            raise UserError(f"NeRF checkpoint {path} does not exist")
        try:
            state = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as exc:
            raise UserError(f"{path} is not a NeRF checkpoint ({exc})") from exc
        if not isinstance(state, dict) or state.get("format") != "activescout-nerf":
            raise UserError(f"{path} is not an activescout NeRF checkpoint")
        if state["version"] != CHECKPOINT_VERSION:
            raise UserError(f"{path} has checkpoint version {state['version']}, this code "
                            f"reads version {CHECKPOINT_VERSION}; retrain the NeRF")
        if state["map_name"] != map_name:
            raise UserError(f"{path} is a NeRF of map {state['map_name']!r}, not {map_name!r};"
                            f" train one for {map_name!r} or load it with its own map")
        try:
            config = NerfConfig.from_dict(state["config"])
        except TypeError as exc:  # a field this code does not know (or lacks)
            raise UserError(f"{path} was written with another NeRF config ({exc}); retrain "
                            "the NeRF with this version") from exc
        nerf = cls(state["box"], config, device=device, seed=state["seed"], map_name=map_name)
        nerf.fields.load_state_dict(state["fields"])
        nerf.occupancy.load_state_dict(state["occupancy"])
        if state["optimizer"] is not None:
            nerf.trainer.optimizer.load_state_dict(state["optimizer"])
        nerf.trainer.step_count = state["trainer"]["step_count"]
        nerf.trainer.rgb_ema = state["trainer"]["rgb_ema"]
        nerf.trainer.depth_ema = state["trainer"]["depth_ema"]
        nerf.rng.bit_generator.state = state["rng"]
        nerf.generator.set_state(state["generator"])
        if state["buffer"] is not None:
            nerf._restore_buffer(state["buffer"])
        return nerf

    def _restore_buffer(self, b: dict) -> None:
        intr = Intrinsics(*b["intrinsics"])
        buf = ImageBuffer(intr, self.members, self.device)
        if "rgb" in b:
            for i in range(b["n"]):
                buf.append(b["rgb"][i].numpy(), b["depth"][i].numpy(), b["poses"][i],
                           b["weights"][:, i].numpy())
            buf.weights[:, : b["n"]] = b["weights"]
        buf.depth_sum_m, buf.depth_count = b["depth_sum_m"], b["depth_count"]
        self.buffer = buf


def _composite_member(field: Field, piece: tuple, sums: tuple) -> None:
    """Add one member's colour, depth and their second moments over a group of pieces of
    the rays ``ray`` to its sums, and spend its transmittance."""
    ray, pts, ok, delta_m, t_mid = piece
    trans, sw, swc, swc2, swt, swt2 = sums
    sigma = torch.zeros(ok.shape, device=pts.device)
    rgb = torch.zeros(*ok.shape, 3, device=pts.device)
    sigma[ok], rgb[ok] = field(pts)
    tau = sigma * delta_m
    before = torch.cumsum(tau, dim=1) - tau
    wts = trans[ray, None] * torch.exp(-before) * (1 - torch.exp(-tau))
    sw[ray] += wts.sum(1)
    swc[ray] += (wts[..., None] * rgb).sum(1)
    swc2[ray] += (wts[..., None] * rgb**2).sum(1)
    wt64, tm64 = wts.double(), t_mid.double()
    swt[ray] += (wt64 * tm64).sum(1)
    swt2[ray] += (wt64 * tm64**2).sum(1)
    trans[ray] *= torch.exp(-tau.sum(1))


def psnr_db(pred: np.ndarray, true: np.ndarray) -> float:
    """PSNR in dB of images with values in [0, 1]."""
    mse = float(np.mean((np.asarray(pred, np.float64) - np.asarray(true, np.float64)) ** 2))
    return float(10.0 * np.log10(1.0 / max(mse, 1e-10)))
