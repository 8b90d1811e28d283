"""Positional encodings of points in the scene box: feature planes, hash grids.

All encodings map points in metres (N, 3) to features (N, out_dim). The fast ones
gather every level in one call of :class:`WeightedGather`: one ``embedding_bag`` for
the forward pass and one scatter-add for the backward pass, whatever the number of
levels and corners, so fusing levels (not a Python loop of small gathers, each with its
own autograd node and scatter) is where the speed comes from. On CPU the plane encoding
goes further: texels, weights, gather and scatter of every plane in one kernel per
direction (:class:`PlaneKernels`, :mod:`activescout.nerf.kernels`).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from activescout.nerf import kernels
from activescout.nerf.config import EncodingConfig
from activescout.nerf.rowgrad import RowGrad

_PRIMES = (1, 2654435761, 805459861)


class WeightedGather(torch.autograd.Function):
    """``out[n, g] = sum_j w[n, g, j] * table[idx[n, g, j]]``: interpolation of every level
    and corner in one gather. The table's gradient goes into its ``RowGrad`` where one is
    given (:mod:`activescout.nerf.rowgrad`: added straight into a buffer the optimiser
    reads, the table gets no ``.grad``), else it is an ordinary dense gradient."""

    @staticmethod
    def forward(ctx, table: torch.Tensor, idx: torch.Tensor, w: torch.Tensor,
                row_grad: RowGrad | None = None) -> torch.Tensor:
        # embedding_bag with per-sample weights is the gather and the weighted sum in one
        # kernel (fbgemm on CPU): ~3x faster than index_select then multiply and sum
        corners = idx.shape[-1]
        out = F.embedding_bag(idx.reshape(-1, corners), table, mode="sum",
                              per_sample_weights=w.reshape(-1, corners).to(table.dtype))
        ctx.save_for_backward(idx, w)
        ctx.table_shape = table.shape
        ctx.row_grad = row_grad
        return out.view(*idx.shape[:-1], table.shape[1])

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        idx, w = ctx.saved_tensors
        if ctx.row_grad is not None:
            ctx.row_grad.add(idx, w, grad_out)
            return None, None, None, None
        # the caller's features are a permuted view (point-major out of plane-major
        # gathers): a contiguous gradient first keeps the product below contiguous, so
        # the reshape for the scatter is a view and not a second copy (~1.5x backward)
        src = grad_out.contiguous().unsqueeze(-2) * w.unsqueeze(-1)
        grad = torch.zeros(ctx.table_shape, dtype=src.dtype, device=src.device)
        grad.index_add_(0, idx.reshape(-1), src.reshape(-1, ctx.table_shape[1]))
        return grad, None, None, None


class Encoding(nn.Module):
    """Base class: a scene box in metres and an output width.

    :meth:`use_row_grads` makes the fused encodings put their tables' gradients into
    ``RowGrad`` buffers (for the optimisers of :mod:`activescout.nerf.optim`); the
    ensemble does.
    """

    out_dim: int

    def __init__(self, lo_m: np.ndarray, hi_m: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("lo_m", torch.as_tensor(np.asarray(lo_m), dtype=torch.float32))
        self.register_buffer("hi_m", torch.as_tensor(np.asarray(hi_m), dtype=torch.float32))
        self.row_grads: dict[nn.Parameter, RowGrad] = {}

    def use_row_grads(self) -> dict[nn.Parameter, RowGrad]:
        """Each table's ``RowGrad`` (made on the first call): from now on the tables'
        gradients go there."""
        if not self.row_grads:
            self.row_grads = {p: RowGrad(p) for p in self.parameters()}
        return self.row_grads

    @property
    def extent_m(self) -> np.ndarray:
        return (self.hi_m - self.lo_m).cpu().numpy().astype(np.float64)

    def gather(self, table: torch.Tensor, idx: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        return WeightedGather.apply(table, idx, w, self.row_grads.get(table))

    def local(self, points_m: torch.Tensor) -> torch.Tensor:
        """Points relative to the box corner, clamped into the box (NaN to the corner, so a
        bad point can never index outside a table)."""
        rel = torch.nan_to_num(points_m - self.lo_m, nan=0.0)
        return torch.minimum(torch.clamp(rel, min=0.0), self.hi_m - self.lo_m)


def _geometric(coarsest: float, finest: float, levels: int) -> list[float]:
    if levels == 1:
        return [finest]
    ratio = (finest / coarsest) ** (1.0 / (levels - 1))
    return [coarsest * ratio**i for i in range(levels)]


class PlaneEncoding(Encoding):
    """Multi-resolution dense planes over (x, y), coarse (x, z) / (y, z) planes and a
    multi-resolution line over z; bilinear (planes) and linear (line) interpolation.

    Features of all planes and lines are concatenated (not multiplied, as in K-planes), so
    the MLP decides how a column's xy features and a height's z features combine.
    """

    def __init__(self, lo_m, hi_m, cfg: EncodingConfig, generator: torch.Generator) -> None:
        super().__init__(lo_m, hi_m)
        ext = self.extent_m
        planes = [(0, 1, t, t) for t in _geometric(cfg.plane_coarsest_m, cfg.plane_finest_m,
                                                    cfg.plane_levels)]
        if cfg.side_plane_m > 0:
            planes += [(0, 2, cfg.side_plane_m, cfg.side_plane_m),
                       (1, 2, cfg.side_plane_m, cfg.side_plane_m)]
        axes_a, axes_b, n_a, n_b, offsets = [], [], [], [], []
        total = 0
        for a, b, ta, tb in planes:
            na = int(math.ceil(ext[a] / ta)) + 1
            nb = int(math.ceil(ext[b] / tb)) + 1
            axes_a.append(a)
            axes_b.append(b)
            n_a.append(na)
            n_b.append(nb)
            offsets.append(total)
            total += na * nb
        lines = _geometric(cfg.z_coarsest_m, cfg.z_finest_m, cfg.z_levels) if cfg.z_levels else []
        n_z = [int(math.ceil(ext[2] / t)) + 1 for t in lines]
        z_off = np.concatenate([[0], np.cumsum(n_z)[:-1]]).astype(np.int64) if n_z else []
        f = cfg.features
        self.plane_table = nn.Parameter(_uniform((total, f), cfg.init_scale, generator))
        self.line_table = nn.Parameter(_uniform((max(int(sum(n_z)), 1), f), cfg.init_scale,
                                                generator))
        self.register_buffer("axes_a", torch.tensor(axes_a))
        self.register_buffer("axes_b", torch.tensor(axes_b))
        ext_t = torch.tensor(ext, dtype=torch.float32)
        self.register_buffer("n_a", torch.tensor(n_a))
        self.register_buffer("n_b", torch.tensor(n_b))
        self.register_buffer("scale_a", (torch.tensor(n_a) - 1) / ext_t[axes_a])
        self.register_buffer("scale_b", (torch.tensor(n_b) - 1) / ext_t[axes_b])
        self.register_buffer("offsets", torch.tensor(offsets))
        self.register_buffer("corner_rows", torch.stack(
            [torch.zeros_like(self.n_a), torch.ones_like(self.n_a), self.n_a, self.n_a + 1], -1),
            persistent=False)
        self.register_buffer("n_z", torch.tensor(n_z, dtype=torch.long))
        self.register_buffer("scale_z", (torch.tensor(n_z, dtype=torch.float32) - 1) / ext_t[2])
        self.register_buffer("z_off", torch.as_tensor(np.asarray(z_off, dtype=np.int64)))
        self.n_planes, self.n_lines = len(planes), len(lines)
        self.out_dim = f * (self.n_planes + self.n_lines)

    def forward(self, points_m: torch.Tensor) -> torch.Tensor:
        local = self.local(points_m)
        if kernels.applies(local, self.plane_table, self.line_table):
            return PlaneKernels.apply(self.plane_table, self.line_table, local.contiguous(),
                                      self)
        return self._forward_torch(local)

    def geometry(self) -> tuple[np.ndarray, ...]:
        """The planes' and lines' layout, as the CPU kernels take it."""
        return tuple(t.numpy() for t in (self.axes_a, self.axes_b, self.scale_a,
                                          self.scale_b, self.n_a, self.n_b, self.offsets,
                                          self.scale_z, self.n_z, self.z_off))

    def _forward_torch(self, local: torch.Tensor) -> torch.Tensor:
        """The encoding in whole-tensor torch operations (other devices than the CPU)."""
        # plane-major layout (G, N, corners): the backward scatter-add then walks one
        # table after the other over spatially sorted points (2x faster than point-major)
        p = local.T  # (3, N)
        ca = p[self.axes_a] * self.scale_a[:, None]  # (G, N) in texels
        cb = p[self.axes_b] * self.scale_b[:, None]
        ia = torch.clamp(ca.floor(), max=(self.n_a - 2).to(ca.dtype)[:, None]).clamp(min=0)
        ib = torch.clamp(cb.floor(), max=(self.n_b - 2).to(cb.dtype)[:, None]).clamp(min=0)
        base = self.offsets[:, None] + ib.long() * self.n_a[:, None] + ia.long()
        # corners (a, b) = (0, 0), (1, 0), (0, 1), (1, 1)
        idx = base[..., None] + self.corner_rows[:, None, :]
        w = _bilinear_weights(ca - ia, cb - ib)
        feats = [self.gather(self.plane_table, idx, w)]  # (G, N, F)
        if self.n_lines:
            cz = p[2:3] * self.scale_z[:, None]  # (L, N)
            iz = torch.clamp(cz.floor(), max=(self.n_z - 2).to(cz.dtype)[:, None]).clamp(min=0)
            zb = self.z_off[:, None] + iz.long()
            idx_z = zb[..., None] + torch.arange(2, device=zb.device)
            feats.append(self.gather(self.line_table, idx_z, _lerp_weights(cz - iz)))
        # (N, G + L, F) in one copy out of the plane-major gathers: per point, the
        # features of each plane then of each line
        return torch.cat([f.permute(1, 0, 2) for f in feats], dim=1).view(len(local), -1)


class PlaneKernels(torch.autograd.Function):
    """:class:`PlaneEncoding` on CPU: the fused kernels of :mod:`activescout.nerf.kernels`
    (the same rows and weights as its torch path; 3-4x faster per pass on philly_cc).
    The tables' gradients go into their ``RowGrad`` where the encoding has them, else
    they are ordinary dense gradients."""

    @staticmethod
    def forward(ctx, plane_table: torch.Tensor, line_table: torch.Tensor,
                local: torch.Tensor, enc: PlaneEncoding) -> torch.Tensor:
        out = torch.empty(len(local), enc.n_planes + enc.n_lines, plane_table.shape[1])
        kernels.plane_features(local.numpy(), *enc.geometry(), plane_table.detach().numpy(),
                               line_table.detach().numpy(), out.numpy())
        ctx.save_for_backward(local)
        ctx.enc = enc
        return out.view(len(local), -1)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        (local,) = ctx.saved_tensors
        enc = ctx.enc
        grad = grad_out.float().contiguous().view(len(local), enc.n_planes + enc.n_lines, -1)
        targets, dense = [], []
        upstream_sum = grad.sum()  # one for both tables: they share the gradient
        for table in (enc.plane_table, enc.line_table):
            row_grad = enc.row_grads.get(table)
            if row_grad is not None:
                targets += row_grad.open(upstream_sum)
                dense.append(None)
            else:
                dense.append(torch.zeros_like(table))
                targets += [dense[-1], torch.zeros(table.shape[0], dtype=torch.uint8)]
        kernels.plane_scatter(local.numpy(), *enc.geometry(), grad.numpy(),
                              *(t.numpy() for t in targets))
        return dense[0], dense[1], None, None


def _bilinear_weights(frac_a: torch.Tensor, frac_b: torch.Tensor) -> torch.Tensor:
    """Bilinear weights (..., 4) of the corners (a, b) = (0, 0), (1, 0), (0, 1), (1, 1).
    Four products of whole tensors, then one stack: an outer product of the two
    (..., 2) linear weights broadcasts over dimensions 2 wide, which runs ~3x slower."""
    low_a, low_b = 1 - frac_a, 1 - frac_b
    return torch.stack([low_b * low_a, low_b * frac_a, frac_b * low_a, frac_b * frac_a], -1)


def _lerp_weights(frac: torch.Tensor) -> torch.Tensor:
    """Linear interpolation weights (..., 2) of the lower and upper neighbour."""
    return torch.stack([1 - frac, frac], dim=-1)


def _uniform(shape: tuple[int, int], scale: float, generator: torch.Generator) -> torch.Tensor:
    return (torch.rand(shape, generator=generator) * 2 - 1) * scale


def _hash_resolutions(ext: np.ndarray, cfg: EncodingConfig) -> list[np.ndarray]:
    """Per level, vertices per axis: cubic cells from ``base`` cells over the longest axis
    to ``hash_finest_m`` metres."""
    finest_cells = max(ext) / cfg.hash_finest_m
    cells = _geometric(cfg.hash_base_cells, finest_cells, cfg.hash_levels)
    return [np.maximum(np.ceil(c * ext / max(ext)), 1).astype(np.int64) + 1 for c in cells]


class HashEncoding(Encoding):
    """Instant-NGP multi-resolution hash grid, every level gathered in one fused call."""

    def __init__(self, lo_m, hi_m, cfg: EncodingConfig, generator: torch.Generator) -> None:
        super().__init__(lo_m, hi_m)
        ext = self.extent_m
        size = 2**cfg.hash_log2_size
        res = _hash_resolutions(ext, cfg)
        self.register_buffer("res", torch.tensor(np.stack(res)))  # (L, 3) vertices per axis
        self.register_buffer("scale", (self.res - 1).float() / torch.tensor(ext).float())
        dense = [int(np.prod(r)) <= size for r in res]
        self.register_buffer("dense", torch.tensor(dense))
        self.register_buffer("offsets", torch.arange(len(res)) * size)
        self.size = size
        self.table = nn.Parameter(_uniform((size * len(res), cfg.hash_features), cfg.init_scale,
                                           generator))
        corners = torch.tensor([[(c >> k) & 1 for k in range(3)] for c in range(8)])
        self.register_buffer("corners", corners)  # (8, 3)
        self.register_buffer("primes", torch.tensor(_PRIMES))
        self.out_dim = cfg.hash_features * len(res)

    def forward(self, points_m: torch.Tensor) -> torch.Tensor:
        p = self.local(points_m)
        c = p[:, None, :] * self.scale  # (N, L, 3)
        i0 = torch.minimum(c.floor(), (self.res - 2).float()).clamp(min=0)
        frac = c - i0
        vert = i0.long()[:, :, None, :] + self.corners  # (N, L, 8, 3)
        dense_idx = vert[..., 0] + self.res[:, None, 0] * (
            vert[..., 1] + self.res[:, None, 1] * vert[..., 2])
        hashed = (vert[..., 0] * self.primes[0]) ^ (vert[..., 1] * self.primes[1]) ^ (
            vert[..., 2] * self.primes[2])
        idx = torch.where(self.dense[:, None], dense_idx, hashed % self.size)
        idx = idx + self.offsets[:, None]
        wc = torch.where(self.corners.bool(), frac[:, :, None, :], 1 - frac[:, :, None, :])
        w = wc.prod(-1)  # (N, L, 8)
        return self.gather(self.table, idx, w).flatten(1)


class NaiveHashEncoding(Encoding):
    """The same hash grid written the obvious way: one table per level, a Python loop
    over levels and corners, autograd through advanced indexing. Benchmark baseline."""

    def __init__(self, lo_m, hi_m, cfg: EncodingConfig, generator: torch.Generator) -> None:
        super().__init__(lo_m, hi_m)
        ext = self.extent_m
        self.size = 2**cfg.hash_log2_size
        self.levels = _hash_resolutions(ext, cfg)
        self.tables = nn.ParameterList(
            nn.Parameter(_uniform((self.size, cfg.hash_features), cfg.init_scale, generator))
            for _ in self.levels
        )
        self.ext = torch.tensor(ext).float()
        self.out_dim = cfg.hash_features * len(self.levels)

    def forward(self, points_m: torch.Tensor) -> torch.Tensor:
        p = self.local(points_m)
        feats = []
        for res, table in zip(self.levels, self.tables, strict=True):
            r = torch.tensor(res, device=p.device)
            c = p * ((r - 1).float() / self.ext.to(p.device))
            i0 = torch.minimum(c.floor(), (r - 2).float()).clamp(min=0)
            frac = c - i0
            i0 = i0.long()
            level = 0
            for corner in range(8):
                bits = [(corner >> k) & 1 for k in range(3)]
                v = i0 + torch.tensor(bits, device=p.device)
                h = ((v[:, 0] * _PRIMES[0]) ^ (v[:, 1] * _PRIMES[1]) ^ (v[:, 2] * _PRIMES[2]))
                wt = torch.ones_like(frac[:, 0])
                for k in range(3):
                    wt = wt * (frac[:, k] if bits[k] else 1 - frac[:, k])
                level = level + wt[:, None] * table[h % self.size]
            feats.append(level)
        return torch.cat(feats, dim=1)


def make_encoding(lo_m, hi_m, cfg: EncodingConfig, generator: torch.Generator) -> Encoding:
    kinds = {"planes": PlaneEncoding, "hash": HashEncoding, "hash-naive": NaiveHashEncoding}
    if cfg.kind not in kinds:
        raise ValueError(f"unknown encoding {cfg.kind!r}; choose one of {', '.join(kinds)}")
    return kinds[cfg.kind](lo_m, hi_m, cfg, generator)
