"""Occupancy grid: which cells of the scene box may hold density, to skip empty space.

Depth is observed, so the cameras tell directly which space is empty: every cell a
camera ray crossed in front of its observed surface is *seen free*, every cell holding
an observed surface point is *surface*. A cell is occupied when it is surface, when no
camera has seen it (unknown: the renderer keeps sampling the field there, so members
can disagree about space no camera has seen, which is the information the scout looks
for), or when the field itself puts density there: the density estimate per cell is an
exponential moving maximum (as in Instant-NGP and nerfacc), refreshed every few
training steps on a random subset of the seen cells, so floaters the field grows in
seen space are sampled (and rendered) rather than hidden; and trained away:
``free_points`` draws points in seen cells clear of surfaces, half of them in the
floaters the estimate found, for the trainer's free-space loss.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from activescout.nerf import grid_kernels


class OccupancyGrid:
    def __init__(self, lo_m: np.ndarray, hi_m: np.ndarray, cell_m: float, coarse_factor: int,
                 threshold: float, decay: float, device: torch.device) -> None:
        self.device = device
        self.lo = torch.as_tensor(np.asarray(lo_m), dtype=torch.float32, device=device)
        self.hi = torch.as_tensor(np.asarray(hi_m), dtype=torch.float32, device=device)
        ext = (self.hi - self.lo).cpu().numpy()
        self.dims = np.maximum(np.ceil(ext / cell_m), 1).astype(np.int64)  # (nx, ny, nz)
        self.cell = torch.as_tensor(ext / self.dims, dtype=torch.float32, device=device)
        self.coarse_factor = int(coarse_factor)
        self.threshold = float(threshold)
        self.decay = float(decay)
        n = int(np.prod(self.dims))
        self.ema = torch.zeros(n, device=device)
        self.seen = torch.zeros(n, dtype=torch.bool, device=device)
        self.surface = torch.zeros(n, dtype=torch.bool, device=device)
        self._forget_derived()

    def _forget_derived(self) -> None:
        """Drop what is derived from seen / surface (after new marks or a load)."""
        self._stale = True
        self._near_surface: torch.Tensor | None = None  # surface grown by one cell
        self._closed_surface: torch.Tensor | None = None  # surface closed by one cell
        self._free_seen: torch.Tensor | None = None  # flat indices; None: to recompute
        self._clear: torch.Tensor | None = None  # seen cells not next to a surface
        self._floaters: torch.Tensor | None = None  # those the field calls dense

    def near_surface(self) -> torch.Tensor:
        """The surface cells grown by one cell (refresh's closure and the clear cells
        both need it after each batch of new images)."""
        if self._near_surface is None:
            self._near_surface = self.dilated(self.surface)
        return self._near_surface

    def closed_surface(self) -> torch.Tensor:
        """The surface cells closed by one cell (grown by one, then shrunk by one): the
        gaps of up to two cells between surface samples at range are filled, and no
        surface moves outwards, so a street beside a wall stays open."""
        if self._closed_surface is None:
            self._closed_surface = ~self.dilated(~self.near_surface())
        return self._closed_surface

    # the occupied bits are derived from seen / surface / ema; many images are marked
    # between two queries (one per control step), so they are recomputed only when read
    @property
    def fine(self) -> torch.Tensor:
        if self._stale:
            self.refresh()
        return self._fine

    @property
    def coarse(self) -> torch.Tensor:
        if self._stale:
            self.refresh()
        return self._coarse

    # --- cell indexing ---------------------------------------------------------------
    def cell_index(self, points_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat cell index (x fastest) and an inside-the-box mask for points (..., 3)."""
        rel = (points_m - self.lo) / self.cell
        ijk = rel.floor().long()
        dims = torch.as_tensor(self.dims, device=points_m.device)
        inside = ((ijk >= 0) & (ijk < dims)).all(-1)
        ijk = torch.minimum(ijk.clamp(min=0), dims - 1)
        flat = ijk[..., 0] + dims[0] * (ijk[..., 1] + dims[1] * ijk[..., 2])
        return flat, inside

    def refresh(self) -> None:
        """Recompute the occupied bits and the coarse (max-pooled) level."""
        shape = (1, 1, *self.dims[::-1].tolist())  # (z, y, x)
        # close the seen mask by one cell away from surfaces: rays one cell apart (far
        # range) or clipping a cell's corner leave single unseen cells inside seen space
        near_seen = self.dilated(self.seen)
        seen = self.seen | (near_seen & ~self.near_surface())
        occ = self.surface | ~seen | (self.ema > self.threshold)
        self._fine = occ
        grid = occ.view(shape).float()
        f = self.coarse_factor
        coarse = F.max_pool3d(grid, kernel_size=f, stride=f, ceil_mode=True)
        self._coarse = coarse[0, 0] > 0  # (cz, cy, cx)
        self._stale = False

    def dilated(self, cells: torch.Tensor) -> torch.Tensor:
        """A flat cell mask grown by one cell along each axis (a 3x3x3 max filter, as
        shifted ORs of bools: ~20x cheaper than a float max-pool on this grid)."""
        grown = cells.view(*self.dims[::-1].tolist())  # (z, y, x)
        for axis in range(3):
            src, n = grown, grown.shape[axis]
            grown = src.clone()
            grown.narrow(axis, 1, n - 1).logical_or_(src.narrow(axis, 0, n - 1))
            grown.narrow(axis, 0, n - 1).logical_or_(src.narrow(axis, 1, n - 1))
        return grown.reshape(-1)

    @property
    def ground_layer(self) -> int:
        """Index of the layer of cells that holds z = 0, the ground (clipped to the grid):
        an observed ground column tops out at this layer's top, not at the ground."""
        nz = int(self.dims[2])
        return int(np.clip(np.floor(-float(self.lo[2]) / float(self.cell[2])), 0, nz - 1))

    @property
    def ground_top_m(self) -> float:
        """The top of the ground layer (m): where a bare observed ground column tops out."""
        return float(self.lo[2]) + (self.ground_layer + 1) * float(self.cell[2])

    def column_tops_m(self, cells: torch.Tensor) -> np.ndarray:
        """(ny, nx) float64: for each (x, y) column of the flat cell mask ``cells``, the
        top of its highest marked cell (m); the bottom of the box where none is marked.
        Collapses the mask into a 2.5-D height field (all below a column's top solid)."""
        nx, ny, nz = (int(d) for d in self.dims)
        column = cells.view(nz, ny, nx)
        any_marked = column.any(dim=0)
        # index of the highest marked cell: the first marked one counted from the top
        highest = nz - 1 - column.flip(0).to(torch.uint8).argmax(dim=0)
        lo_z, cell_z = float(self.lo[2]), float(self.cell[2])
        tops = lo_z + (highest + 1).double() * cell_z
        return torch.where(any_marked, tops, torch.full_like(tops, lo_z)).cpu().numpy()

    def query_fine(self, points_m: torch.Tensor) -> torch.Tensor:
        flat, inside = self.cell_index(points_m)
        return self.fine[flat] & inside

    def query_coarse(self, points_m: torch.Tensor) -> torch.Tensor:
        rel = (points_m - self.lo) / (self.cell * self.coarse_factor)
        ijk = rel.floor().long()
        cz, cy, cx = self.coarse.shape
        dims = torch.tensor([cx, cy, cz], device=points_m.device)
        inside = ((ijk >= 0) & (ijk < dims)).all(-1)
        ijk = torch.minimum(ijk.clamp(min=0), dims - 1)
        return self.coarse[ijk[..., 2], ijk[..., 1], ijk[..., 0]] & inside

    # --- updates ---------------------------------------------------------------------
    def mark(self, free_points_m: torch.Tensor, surface_points_m: torch.Tensor) -> None:
        """Cells holding ``free_points_m`` (in front of an observed surface) become seen;
        cells holding ``surface_points_m`` become surface."""
        if grid_kernels.applies(free_points_m, surface_points_m, self.seen):
            grid_kernels.mark_points(self.seen, self.seen, free_points_m, self.lo, self.cell,
                                     self.dims)
            grid_kernels.mark_points(self.seen, self.surface, surface_points_m, self.lo,
                                     self.cell, self.dims)
        else:
            flat, inside = self.cell_index(free_points_m)
            self.seen[flat[inside]] = True
            flat, inside = self.cell_index(surface_points_m)
            self.seen[flat[inside]] = True
            self.surface[flat[inside]] = True
        self._forget_derived()

    @torch.no_grad()
    def update(self, density_fn: Callable[[torch.Tensor], torch.Tensor], n_cells: int,
               generator: torch.Generator) -> None:
        """Refresh the density estimate of up to ``n_cells`` random seen cells."""
        if self._free_seen is None:  # a scan of every cell: once per batch of new images
            self._free_seen = torch.nonzero(self.seen & ~self.surface).squeeze(1)
        candidates = self._free_seen
        if len(candidates) == 0:
            return
        if len(candidates) > n_cells:
            pick = torch.randint(len(candidates), (n_cells,), generator=generator)
            candidates = candidates[pick.to(candidates.device)]
        sigma = density_fn(self._random_points_in(candidates, generator))
        # cells are drawn with replacement, so one cell can get several (jittered)
        # samples: an indexed assignment would keep whichever write lands last, which
        # depends on the thread count; a scatter max keeps the largest, whatever the order
        self.ema[candidates] = self.ema[candidates] * self.decay  # duplicates write alike
        self.ema.scatter_reduce_(0, candidates, sigma, reduce="amax")
        self._stale = True
        self._floaters = None

    def free_points(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` random points (n, 3) in seen free cells at least one cell from any
        surface cell (a camera saw through them, and a 4 m cell next to a surface may
        hold part of it): half in cells where the field's density estimate is above the
        threshold (floaters, which rendering then evaluates), half in any such cell
        (floaters the estimate has not found yet). Empty before anything was seen."""
        if n <= 0:
            return torch.zeros(0, 3, device=self.device)
        pools = [p for p in (self.floater_cells(), self.clear_cells()) if len(p)]
        if not pools:
            return torch.zeros(0, 3, device=self.device)
        counts = [n // len(pools)] * len(pools)
        counts[-1] += n - sum(counts)
        cells = torch.cat([pool[torch.randint(len(pool), (k,), generator=generator
                                              ).to(pool.device)]
                           for pool, k in zip(pools, counts, strict=True)])
        return self._random_points_in(cells, generator)

    def clear_cells(self) -> torch.Tensor:
        """Flat indices of the seen cells at least one cell from any surface cell."""
        if self._clear is None:
            self._clear = torch.nonzero(self.seen & ~self.near_surface()).squeeze(1)
        return self._clear

    def floater_cells(self) -> torch.Tensor:
        """The clear cells whose density estimate is above the threshold: space the
        cameras saw through that the renderer still evaluates."""
        if self._floaters is None:
            clear = self.clear_cells()
            self._floaters = clear[self.ema[clear] > self.threshold]
        return self._floaters

    def cell_ijk(self, cells: torch.Tensor) -> torch.Tensor:
        """(i, j, k) of flat cell indices (the inverse of ``cell_index``), as floats."""
        dims = torch.as_tensor(self.dims, device=cells.device)
        return torch.stack([cells % dims[0], (cells // dims[0]) % dims[1],
                            cells // (dims[0] * dims[1])], dim=-1).float()

    def _random_points_in(self, cells: torch.Tensor, generator: torch.Generator
                          ) -> torch.Tensor:
        ijk = self.cell_ijk(cells)
        jitter = torch.rand(ijk.shape, generator=generator).to(self.device)
        return self.lo + (ijk + jitter) * self.cell

    def state_dict(self) -> dict:
        # a city grid has millions of cells: the masks as bits, the density estimate
        # (compared with a threshold, decayed by 0.9) in half precision: 12x smaller
        # precision, with the bit that says which side of the threshold each cell was
        def bits(mask: torch.Tensor) -> np.ndarray:
            return np.packbits(mask.cpu().numpy())

        return {
            "ema": self.ema.half().cpu(),
            "dense": bits(self.ema > self.threshold),
            "seen": bits(self.seen),
            "surface": bits(self.surface),
        }

    def load_state_dict(self, state: dict) -> None:
        def mask(bits: np.ndarray) -> torch.Tensor:
            unpacked = np.unpackbits(bits, count=len(self.ema)).astype(bool)
            return torch.as_tensor(unpacked, device=self.device)

        ema, dense = state["ema"].float().to(self.device), mask(state["dense"])
        # the rounded estimate stays on the side of the threshold it was on
        above = torch.nextafter(torch.tensor(self.threshold), torch.tensor(1.0)).item()
        ema = torch.where(dense, ema.clamp(min=above), ema.clamp(max=self.threshold))
        self.ema = ema
        self.seen = mask(state["seen"])
        self.surface = mask(state["surface"])
        self._forget_derived()
