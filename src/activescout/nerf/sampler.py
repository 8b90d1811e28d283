"""Where to evaluate the field along rays.

Rays are ``origin + t * direction`` with the camera's non-unit directions
(:func:`activescout.camera.world_rays`), so ``t`` *is* the z-depth in metres; metric
lengths along a ray are ``dt * |direction|``. Every sampler returns *intervals*
``[t_lo, t_hi]`` that tile the part of the ray they cover, plus the point inside each
interval where the field is evaluated; space between intervals is taken as empty.

* :func:`training_intervals`: depth is observed, so a few strata sit in a band around the
  observed surface and a few tile the free space in front of it; sky rays get strata
  over their whole length in the box (all of it must come out empty).
* :func:`occupied_intervals`: for rendering and transmittance, two-level marching
  through the :class:`~activescout.nerf.occupancy.OccupancyGrid` (coarse pieces, then
  fine pieces inside the occupied coarse ones), keeping the first few occupied pieces of
  each ray (what lies behind them is hidden by the surface they hold).
"""

from __future__ import annotations

import math

import torch

from activescout.nerf import grid_kernels
from activescout.nerf.config import SamplerConfig
from activescout.nerf.occupancy import OccupancyGrid


def ray_box(origins: torch.Tensor, directions: torch.Tensor, lo: torch.Tensor,
            hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Entry and exit ``t`` of each ray in the box (slab method); ``t_far <= t_near`` for
    rays that miss it. ``t_near`` is clamped at 0 (rays start at their origin)."""
    safe = torch.where(directions.abs() < 1e-12, torch.full_like(directions, 1e-12), directions)
    t0 = (lo - origins) / safe
    t1 = (hi - origins) / safe
    t_near = torch.minimum(t0, t1).amax(-1).clamp(min=0.0)
    t_far = torch.maximum(t0, t1).amin(-1)
    return t_near, t_far


def training_intervals(depth_t: torch.Tensor, dir_norm: torch.Tensor, t_far: torch.Tensor,
                       cfg: SamplerConfig, generator: torch.Generator
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Strata for rays with observed z-depth ``depth_t`` (0 = sky). Returns ``t_lo, t_hi,
    t_sample``, each (R, free_samples + surface_samples), sorted along each ray."""
    n_f, n_s = cfg.free_samples, cfg.surface_samples
    near = cfg.near_m / dir_norm
    sky = depth_t <= 0
    margin = torch.clamp(cfg.surface_margin_frac * depth_t * dir_norm,
                         min=cfg.surface_margin_m) / dir_norm
    band_lo = torch.maximum(depth_t - margin, near + 1e-3)
    band_hi = torch.minimum(depth_t + margin, torch.maximum(t_far, band_lo + 1e-3))
    # edges: n_f strata over [near, band_lo], n_s over [band_lo, band_hi] (surface rays);
    # n_f + n_s strata over [near, t_far] (sky rays)
    u_f = torch.linspace(0, 1, n_f + 1, device=depth_t.device)
    u_s = torch.linspace(0, 1, n_s + 1, device=depth_t.device)[1:]
    edges_surface = torch.cat([
        near[:, None] + (band_lo - near)[:, None] * u_f,
        band_lo[:, None] + (band_hi - band_lo)[:, None] * u_s,
    ], dim=1)
    u_all = torch.linspace(0, 1, n_f + n_s + 1, device=depth_t.device)
    far = torch.maximum(t_far, near + 1e-3)
    edges_sky = near[:, None] + (far - near)[:, None] * u_all
    edges = torch.where(sky[:, None], edges_sky, edges_surface)
    t_lo, t_hi = edges[:, :-1], edges[:, 1:]
    u = torch.rand(t_lo.shape, generator=generator).to(t_lo.device)
    return t_lo, t_hi, t_lo + (t_hi - t_lo) * u


def occupied_intervals(origins: torch.Tensor, directions: torch.Tensor, t_near: torch.Tensor,
                       t_far: torch.Tensor, occ: OccupancyGrid, cfg: SamplerConfig
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``t_lo, t_hi, valid`` (R, fine_keep): the first occupied fine pieces of each ray
    between ``t_near`` and ``t_far`` (invalid slots have zero length), and ``resume`` (R,):
    where a further pass must start because a list was full (``t_far`` when done)."""
    dir_norm = directions.norm(dim=-1)
    step0 = cfg.coarse_step_m / dir_norm
    length = (t_far - t_near).clamp(min=0.0)
    n0 = max(1, int(math.ceil(float((length / step0).max())))) if len(length) else 1
    splits = max(1, int(math.ceil(cfg.coarse_step_m / cfg.fine_step_m)))
    u = torch.arange(splits, device=origins.device, dtype=origins.dtype) / splits
    if grid_kernels.applies(origins, occ.lo) and origins.dtype == torch.float32:
        return grid_kernels.occupied_intervals(origins, directions, t_near, t_far, step0, n0,
                                               u, occ, cfg.coarse_keep, cfg.fine_keep)
    k = torch.arange(n0, device=origins.device, dtype=origins.dtype)
    a = t_near[:, None] + k * step0[:, None]
    b = torch.minimum(a + step0[:, None], t_far[:, None])
    valid = a < t_far[:, None]
    # a coarse piece is at most half a coarse cell long, so testing both of its ends
    # finds every coarse cell it crosses (but for corners it barely clips)
    # (consecutive pieces share ends: look up each end once)
    ends = torch.cat([a, b[:, -1:]], dim=1)
    hit = occ.query_coarse(origins[:, None] + ends[..., None] * directions[:, None])
    valid &= hit[:, :-1] | hit[:, 1:]
    coarse_full = valid.sum(1) > cfg.coarse_keep
    a, b, valid = _compact(a, b, valid, cfg.coarse_keep, t_far)
    resume = torch.where(coarse_full, b[:, -1], t_far)
    width = (b - a)[..., None] / splits
    a1 = (a[..., None] + (b - a)[..., None] * u).flatten(1)
    b1 = a1 + width.expand(-1, -1, splits).flatten(1)
    valid1 = valid[..., None].expand(-1, -1, splits).flatten(1)
    mid1 = 0.5 * (a1 + b1)
    valid1 = valid1 & occ.query_fine(origins[:, None] + mid1[..., None] * directions[:, None])
    fine_full = valid1.sum(1) > cfg.fine_keep
    t_lo, t_hi, valid_out = _compact(a1, b1, valid1, cfg.fine_keep, t_far)
    resume = torch.where(fine_full, t_hi[:, -1], resume)
    return t_lo, t_hi, valid_out, resume


def _compact(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor, keep: int,
             t_far: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move the first ``keep`` valid entries of each row to the front (order kept)."""
    rank = torch.cumsum(valid.long(), dim=1) - 1
    take = valid & (rank < keep)
    rows = torch.arange(a.shape[0], device=a.device)[:, None].expand_as(a)
    fill = t_far[:, None].expand(-1, keep).clone()
    out_a, out_b = fill.clone(), fill
    out_a[rows[take], rank[take]] = a[take]
    out_b[rows[take], rank[take]] = b[take]
    count = valid.sum(1).clamp(max=keep)
    out_valid = torch.arange(keep, device=a.device)[None, :] < count[:, None]
    return out_a, out_b, out_valid
