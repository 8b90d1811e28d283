"""Fused CPU kernels (numba) for the occupancy grid: marking the space a camera saw
through, and marching rays through the grid for rendering.

Both replace chains of whole-tensor torch steps over (rays x samples) points: the torch
path builds every sample point, then a cell index per point in ~15 passes (subtract,
divide, floor, compare, clamp, ...), then masks; here one loop per ray computes the
same float32 values in the same order (a product, then a sum: no fused multiply-add;
the same divisions and floors), so the cells and intervals are bit for bit the torch
path's (tests/test_nerf_grid_kernels.py), and it stops where the torch path's masks
would discard the rest of a ray. Off with :mod:`activescout.nerf.kernels`'s switch
(``kernels.enabled``, ``ACTIVESCOUT_CPU_KERNELS=0``) or with this module's ``enabled``
alone (the tests and bench/bench_nerf.py ``--part step`` compare the two paths with the
field's kernels on); other devices take the torch path.
"""

from __future__ import annotations

import numpy as np
import torch
from numba import njit

from activescout.nerf import kernels

_FLAGS = dict(nogil=True, cache=True, boundscheck=False, error_model="numpy")


enabled = True


def applies(*tensors: torch.Tensor) -> bool:
    """Whether the kernels take these tensors (CPU, kernels enabled)."""
    return enabled and kernels.enabled and all(t.device.type == "cpu" for t in tensors)


@njit(**_FLAGS)
def _cell(x: np.float32, y: np.float32, z: np.float32, lo: np.ndarray, cell: np.ndarray,
          dims: np.ndarray) -> np.int64:
    """The flat cell (x fastest) holding a point, -1 outside the box
    (``OccupancyGrid.cell_index``'s arithmetic)."""
    i = np.int64(np.floor((x - lo[0]) / cell[0]))
    j = np.int64(np.floor((y - lo[1]) / cell[1]))
    k = np.int64(np.floor((z - lo[2]) / cell[2]))
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        return np.int64(-1)
    return i + dims[0] * (j + dims[1] * k)


@njit(**_FLAGS)
def mark_march(seen: np.ndarray, origins: np.ndarray, directions: np.ndarray,
               step: np.ndarray, end: np.ndarray, n: int, lo: np.ndarray,
               cell: np.ndarray, dims: np.ndarray) -> None:
    """``seen[cell] = True`` for the samples ``t = step * (k + 0.5)``, ``k < n``, with
    ``t < end`` of every ray ``origin + t * direction``: seen (cells,) bool, origins and
    directions (R, 3), step and end (R,), all float32; lo and cell (3,) float32, dims
    (3,) int64."""
    for r in range(origins.shape[0]):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = directions[r, 0], directions[r, 1], directions[r, 2]
        for k in range(n):
            t = step[r] * np.float32(k + 0.5)
            if not t < end[r]:
                break  # t grows with k: no later sample is in front of the surface
            flat = _cell(ox + t * dx, oy + t * dy, oz + t * dz, lo, cell, dims)
            if flat >= 0:
                seen[flat] = True


def mark_free(seen: torch.Tensor, origins: torch.Tensor, directions: torch.Tensor,
              step: torch.Tensor, end: torch.Tensor, n: int, lo: torch.Tensor,
              cell: torch.Tensor, dims: np.ndarray) -> None:
    """:func:`mark_march` on CPU tensors (their numpy views: ``seen`` is set in place)."""
    mark_march(seen.numpy(), _f32(origins), _f32(directions), _f32(step), _f32(end), int(n),
               _f32(lo), _f32(cell), np.asarray(dims, dtype=np.int64))


def _f32(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)



@njit(**_FLAGS)
def mark_cells(mask: np.ndarray, also: np.ndarray, points: np.ndarray, lo: np.ndarray,
               cell: np.ndarray, dims: np.ndarray) -> None:
    """``mask[cell] = also[cell] = True`` (both (cells,) bool, possibly one array) for the
    cell of every point (P, 3) float32 in the box."""
    for p in range(points.shape[0]):
        flat = _cell(points[p, 0], points[p, 1], points[p, 2], lo, cell, dims)
        if flat >= 0:
            mask[flat] = True
            also[flat] = True


def mark_points(mask: torch.Tensor, also: torch.Tensor, points: torch.Tensor,
                lo: torch.Tensor, cell: torch.Tensor, dims: np.ndarray) -> None:
    """:func:`mark_cells` on CPU tensors (set in place through their numpy views)."""
    if len(points):
        mark_cells(mask.numpy(), also.numpy(), _f32(points.reshape(-1, 3)), _f32(lo),
                   _f32(cell), np.asarray(dims, dtype=np.int64))


@njit(**_FLAGS)
def _coarse_hit(x: np.float32, y: np.float32, z: np.float32, coarse: np.ndarray,
                lo: np.ndarray, coarse_cell: np.ndarray) -> bool:
    """``OccupancyGrid.query_coarse`` of one point: coarse (cz, cy, cx) bool."""
    i = np.int64(np.floor((x - lo[0]) / coarse_cell[0]))
    j = np.int64(np.floor((y - lo[1]) / coarse_cell[1]))
    k = np.int64(np.floor((z - lo[2]) / coarse_cell[2]))
    cz, cy, cx = coarse.shape
    if i < 0 or j < 0 or k < 0 or i >= cx or j >= cy or k >= cz:
        return False
    return coarse[k, j, i]


@njit(**_FLAGS)
def occupied_pieces(origins: np.ndarray, directions: np.ndarray, t_near: np.ndarray,
                    t_far: np.ndarray, step0: np.ndarray, n0: int, u: np.ndarray,
                    coarse: np.ndarray, fine: np.ndarray, lo: np.ndarray, cell: np.ndarray,
                    coarse_cell: np.ndarray, dims: np.ndarray, coarse_keep: int,
                    t_lo: np.ndarray, t_hi: np.ndarray, valid: np.ndarray,
                    resume: np.ndarray) -> None:
    """``sampler.occupied_intervals`` ray by ray: coarse pieces ``a = t_near + k step0``
    (``k < n0``) kept when either end is in an occupied coarse cell, the first
    ``coarse_keep`` of them split at ``u`` (splits,) into fine pieces kept when their
    middle is in an occupied fine cell, the first ``fine_keep`` (the width of ``t_lo``)
    of those written out (the rest of a row: ``t_far``, not valid); ``resume`` where a
    list was full. Each ray stops at the first piece past both lists."""
    fine_keep = t_lo.shape[1]
    splits = u.size
    half = np.float32(0.5)
    f_splits = np.float32(splits)
    for r in range(origins.shape[0]):
        ox, oy, oz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = directions[r, 0], directions[r, 1], directions[r, 2]
        far, near, s0 = t_far[r], t_near[r], step0[r]
        for m in range(fine_keep):
            t_lo[r, m] = far
            t_hi[r, m] = far
            valid[r, m] = False
        resume[r] = far
        kept = 0  # coarse pieces kept
        found = 0  # fine pieces kept
        last_b = far  # the end of the last coarse piece kept
        a = near  # the start of piece 0 (k = 0: t_near + 0 * step0)
        hit_a = _coarse_hit(ox + a * dx, oy + a * dy, oz + a * dz, coarse, lo, coarse_cell)
        for k in range(n0):
            if not a < far:
                break  # later pieces start later still: none is valid
            b = min(a + s0, far)
            # the end the torch path tests: the next piece's start, or the last b
            e = near + np.float32(k + 1) * s0 if k + 1 < n0 else b
            hit_e = _coarse_hit(ox + e * dx, oy + e * dy, oz + e * dz, coarse, lo,
                                coarse_cell)
            if hit_a or hit_e:
                if kept == coarse_keep:  # one more than the coarse list holds
                    resume[r] = last_b
                    break
                kept += 1
                last_b = b
                width = (b - a) / f_splits
                for s in range(splits):
                    a1 = a + (b - a) * u[s]
                    b1 = a1 + width
                    mid = half * (a1 + b1)
                    flat = _cell(ox + mid * dx, oy + mid * dy, oz + mid * dz, lo, cell, dims)
                    if flat >= 0 and fine[flat]:
                        if found < fine_keep:
                            t_lo[r, found] = a1
                            t_hi[r, found] = b1
                            valid[r, found] = True
                        found += 1
                        if found == fine_keep + 1:
                            break
                if found == fine_keep + 1:  # one more than the fine list holds
                    resume[r] = t_hi[r, fine_keep - 1]
                    break
            hit_a, a = hit_e, e


def occupied_intervals(origins: torch.Tensor, directions: torch.Tensor, t_near: torch.Tensor,
                       t_far: torch.Tensor, step0: torch.Tensor, n0: int, u: torch.Tensor,
                       occ, coarse_keep: int, fine_keep: int
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`occupied_pieces` on CPU tensors: ``t_lo, t_hi, valid, resume`` as
    ``sampler.occupied_intervals`` returns them."""
    rays = len(origins)
    t_lo = torch.empty(rays, fine_keep)
    t_hi = torch.empty(rays, fine_keep)
    valid = torch.empty(rays, fine_keep, dtype=torch.bool)
    resume = torch.empty(rays)
    occupied_pieces(_f32(origins), _f32(directions), _f32(t_near), _f32(t_far), _f32(step0),
                    int(n0), _f32(u), occ.coarse.contiguous().numpy(),
                    occ.fine.contiguous().numpy(), _f32(occ.lo), _f32(occ.cell),
                    _f32(occ.cell * occ.coarse_factor), np.asarray(occ.dims, dtype=np.int64),
                    int(coarse_keep), t_lo.numpy(), t_hi.numpy(), valid.numpy(),
                    resume.numpy())
    return t_lo, t_hi, valid, resume
