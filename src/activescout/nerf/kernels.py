"""Fused CPU kernels (numba) for the feature tables' gradients and lazy Adam updates.

The tables' backward is ``buffer[idx[p, c]] += w[p, c] * grad[p]`` over every point ``p``
and corner ``c``. In torch that takes a broadcast multiply into a (points x corners x
features) tensor (its innermost dimension is 8 features wide, too short for the
vectorised loop: ~1.3 ns per element) and then an ``index_add_`` of it; one loop that
adds each product where it goes costs a quarter of the two on an AMX-BF16 Xeon (cpu-fast on
philly_cc: 1.6 vs 7-10 ms per member and step, ``python bench/bench_nerf.py --part
kernels``). The loop adds in the same order as ``index_add_`` (point after point, corner
after corner) and rounds the same way (a product, then a sum: no fused multiply-add), so
the buffer is bit for bit the torch one.

Every kernel takes numpy views of contiguous CPU tensors (no copies) and releases the
GIL, so the ensemble's members run theirs side by side. Other devices or dtypes take the
torch expressions next to each call, as does everything with ``enabled = False`` (or
``ACTIVESCOUT_CPU_KERNELS=0`` in the environment; the bench compares the two).
Compiled code is cached next to this file (``cache=True``): the first process compiles
(a few seconds), later ones load it.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from numba import njit

enabled = os.environ.get("ACTIVESCOUT_CPU_KERNELS", "1") != "0"

_FLAGS = dict(nogil=True, cache=True, boundscheck=False, error_model="numpy")


def applies(*tensors: torch.Tensor) -> bool:
    """Whether the kernels take these tensors: on CPU, float32 values, int64 indices."""
    return enabled and all(t.device.type == "cpu" and t.dtype in (torch.float32, torch.int64)
                           for t in tensors)


@njit(**_FLAGS)
def scatter_weighted_rows(buffer: np.ndarray, flags: np.ndarray, idx: np.ndarray,
                          w: np.ndarray, grad: np.ndarray) -> None:
    """``buffer[idx[p, c]] += w[p, c] * grad[p]`` and ``flags[idx[p, c]] = 1``: buffer
    (rows, F), flags (rows,), idx and w (P, C), grad (P, F)."""
    points, corners = idx.shape
    features = grad.shape[1]
    for p in range(points):
        g = grad[p]
        for c in range(corners):
            r = idx[p, c]
            flags[r] = 1
            row = buffer[r]
            wc = w[p, c]
            for f in range(features):
                row[f] += wc * g[f]


@njit(**_FLAGS)
def flagged_rows(flags: np.ndarray) -> np.ndarray:
    """The rows whose flag is set, ascending. Ascending rows are walked by the update
    after in memory order, which the prefetcher follows (in the order of first touch the
    same update ran 1.3x slower on cpu-fast's tables)."""
    n = 0
    for r in range(flags.size):
        n += flags[r] != 0
    out = np.empty(n, dtype=np.int64)
    k = 0
    for r in range(flags.size):
        if flags[r] != 0:
            out[k] = r
            k += 1
    return out


@njit(**_FLAGS)
def zero_rows(buffer: np.ndarray, rows: np.ndarray) -> None:
    """``buffer[rows] = 0``."""
    features = buffer.shape[1]
    for i in range(rows.size):
        row = buffer[rows[i]]
        for f in range(features):
            row[f] = 0.0


@njit(**_FLAGS)
def adam_rows(param: np.ndarray, exp_avg: np.ndarray, exp_avg_sq: np.ndarray,
              grad: np.ndarray, rows: np.ndarray, lr: float, beta1: float, beta2: float,
              eps: float, step: float) -> None:
    """One Adam update (Kingma and Ba, Alg. 1; torch's order of operations) of the given
    distinct rows of ``param`` and its moments, from the same rows of ``grad``."""
    features = param.shape[1]
    b1 = np.float32(1.0 - beta1)
    b2 = np.float32(beta2)
    c2 = np.float32(1.0 - beta2)
    bias2 = np.float32(1.0 - beta2**step)
    step_size = np.float32(lr / (1.0 - beta1**step))
    e = np.float32(eps)
    for i in range(rows.size):
        r = rows[i]
        p, m, v, g = param[r], exp_avg[r], exp_avg_sq[r], grad[r]
        for f in range(features):
            m[f] = m[f] + b1 * (g[f] - m[f])
            v[f] = v[f] * b2 + c2 * (g[f] * g[f])
            p[f] -= step_size * (m[f] / (np.sqrt(v[f] / bias2) + e))


# The plane encoding (activescout.nerf.encoding.PlaneEncoding) in one pass per direction:
# per plane g the texel of each point, its four corners' rows and bilinear weights, and
# per z line l its two neighbours, computed in float32 as the torch path computes them
# (so the same rows and weights), without the ~20 whole-tensor steps (floors, clamps,
# stacks, a gather, a permuted copy) the torch path takes: the features come out in
# their final (point, plane or line, feature) layout. Planes then lines, plane-major
# (g outer, points inner), the torch path's order too, so the backward adds into the
# tables in the order ``index_add_`` does.

@njit(**_FLAGS)
def _texel(coord: np.float32, scale: np.float32, size: np.int64) -> tuple:
    """The lower texel of ``coord`` (clamped to the table) and the fraction past it."""
    c = coord * scale
    i = min(np.floor(c), np.float32(size - 2))
    i = max(i, np.float32(0.0))
    return np.int64(i), c - i


@njit(**_FLAGS)
def _bilinear(point: np.ndarray, g: int, axes_a: np.ndarray, axes_b: np.ndarray,
              scale_a: np.ndarray, scale_b: np.ndarray, n_a: np.ndarray, n_b: np.ndarray,
              offsets: np.ndarray) -> tuple:
    """In plane ``g``: the row of the corner (0, 0) of the texel holding ``point``, and
    the weights of the corners (a, b) = (0, 0), (1, 0), (0, 1), (1, 1)."""
    ia, fa = _texel(point[axes_a[g]], scale_a[g], n_a[g])
    ib, fb = _texel(point[axes_b[g]], scale_b[g], n_b[g])
    one = np.float32(1.0)
    return (offsets[g] + ib * n_a[g] + ia,
            ((one - fb) * (one - fa), (one - fb) * fa, fb * (one - fa), fb * fa))


@njit(**_FLAGS)
def plane_features(local: np.ndarray, axes_a: np.ndarray, axes_b: np.ndarray,
                   scale_a: np.ndarray, scale_b: np.ndarray, n_a: np.ndarray,
                   n_b: np.ndarray, offsets: np.ndarray, scale_z: np.ndarray,
                   n_z: np.ndarray, z_off: np.ndarray, plane_table: np.ndarray,
                   line_table: np.ndarray, out: np.ndarray) -> None:
    """``out[n, g]``: bilinear features of plane ``g``; ``out[n, G + l]``: linear
    features of z line ``l``; local (N, 3) metres from the box corner, in the box."""
    points, features = local.shape[0], plane_table.shape[1]
    planes = axes_a.size
    one = np.float32(1.0)
    for g in range(planes):
        for n in range(points):
            r, (w0, w1, w2, w3) = _bilinear(local[n], g, axes_a, axes_b, scale_a, scale_b,
                                            n_a, n_b, offsets)
            t0, t1 = plane_table[r], plane_table[r + 1]
            t2, t3 = plane_table[r + n_a[g]], plane_table[r + n_a[g] + 1]
            o = out[n, g]
            for f in range(features):
                o[f] = w0 * t0[f] + w1 * t1[f] + w2 * t2[f] + w3 * t3[f]
    for k in range(scale_z.size):
        for n in range(points):
            iz, fz = _texel(local[n, 2], scale_z[k], n_z[k])
            r = z_off[k] + iz
            w0, w1 = one - fz, fz
            t0, t1 = line_table[r], line_table[r + 1]
            o = out[n, planes + k]
            for f in range(features):
                o[f] = w0 * t0[f] + w1 * t1[f]


@njit(**_FLAGS)
def plane_scatter(local: np.ndarray, axes_a: np.ndarray, axes_b: np.ndarray,
                  scale_a: np.ndarray, scale_b: np.ndarray, n_a: np.ndarray,
                  n_b: np.ndarray, offsets: np.ndarray, scale_z: np.ndarray,
                  n_z: np.ndarray, z_off: np.ndarray, grad: np.ndarray,
                  plane_grad: np.ndarray, plane_flags: np.ndarray, line_grad: np.ndarray,
                  line_flags: np.ndarray) -> None:
    """The tables' gradients of :func:`plane_features` for ``grad`` (N, G + L, F) of its
    output, added into ``plane_grad`` and ``line_grad``; the rows added to are flagged."""
    points, features = local.shape[0], plane_grad.shape[1]
    planes = axes_a.size
    one = np.float32(1.0)
    for g in range(planes):
        for n in range(points):
            r, ws = _bilinear(local[n], g, axes_a, axes_b, scale_a, scale_b, n_a, n_b, offsets)
            rows = (r, r + 1, r + n_a[g], r + n_a[g] + 1)
            go = grad[n, g]
            for c in range(4):
                plane_flags[rows[c]] = 1
                row, wc = plane_grad[rows[c]], ws[c]
                for f in range(features):
                    row[f] += wc * go[f]
    for k in range(scale_z.size):
        for n in range(points):
            iz, fz = _texel(local[n, 2], scale_z[k], n_z[k])
            r = z_off[k] + iz
            go = grad[n, planes + k]
            line_flags[r] = 1
            line_flags[r + 1] = 1
            lo, hi = line_grad[r], line_grad[r + 1]
            for f in range(features):
                lo[f] += (one - fz) * go[f]
                hi[f] += fz * go[f]
