"""The filter grid (cells the Bayes filters live on) and the ground graph targets walk.

Cells are flattened row-major over (ny, nx): cell ``k = iy * nx + ix`` has centre
``(x0 + (ix + 0.5) dx, y0 + (iy + 0.5) dy)``, so ``weights.reshape(ny, nx)`` is an
image with rows along y. Graph nodes are cell indices, so a target's position is a
cell and needs no second numbering.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class FilterGrid:
    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    shape: tuple[int, int]  # (ny, nx)
    inside_building: np.ndarray  # (N,) bool

    @property
    def nx(self) -> int:
        return self.shape[1]

    @property
    def ny(self) -> int:
        return self.shape[0]

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def cell_size_m(self) -> tuple[float, float]:
        return (
            (self.x_range_m[1] - self.x_range_m[0]) / self.nx,
            (self.y_range_m[1] - self.y_range_m[0]) / self.ny,
        )

    @cached_property
    def centres_m(self) -> np.ndarray:
        """(N, 2) cell centres."""
        dx, dy = self.cell_size_m
        xs = self.x_range_m[0] + (np.arange(self.nx) + 0.5) * dx
        ys = self.y_range_m[0] + (np.arange(self.ny) + 0.5) * dy
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        return np.stack([gx.ravel(), gy.ravel()], axis=-1)

    @property
    def free(self) -> np.ndarray:
        return ~self.inside_building

    def cell_of(self, xy_m: np.ndarray) -> np.ndarray:
        """Index of the cell containing each point (clipped to the grid), shape xy.shape[:-1]."""
        xy_m = np.asarray(xy_m, dtype=np.float64)
        dx, dy = self.cell_size_m
        ix = np.clip(((xy_m[..., 0] - self.x_range_m[0]) // dx).astype(int), 0, self.nx - 1)
        iy = np.clip(((xy_m[..., 1] - self.y_range_m[0]) // dy).astype(int), 0, self.ny - 1)
        return iy * self.nx + ix

    def points_at(self, altitude_m: float) -> np.ndarray:
        """(N, 3) cell centres lifted to an altitude (e.g. the targets' box centre)."""
        return np.column_stack([self.centres_m, np.full(self.n_cells, altitude_m)])


def ground_graph(grid: FilterGrid) -> sp.csr_matrix:
    """8-connected graph over the free cells, edge weights in metres.

    A diagonal step is allowed only when both cells it cuts past are free, so no edge
    crosses the corner of a building. Cells inside buildings are isolated nodes.
    """
    ny, nx = grid.shape
    free = grid.free.reshape(ny, nx)
    dx, dy = grid.cell_size_m
    index = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, lengths = [], [], []
    for oy, ox in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = _shifted(index, 0, 0, oy, ox)
        b = _shifted(index, oy, ox, oy, ox)
        ok = free.ravel()[a] & free.ravel()[b]
        if oy and ox:
            side1 = _shifted(index, oy, 0, oy, ox)
            side2 = _shifted(index, 0, ox, oy, ox)
            ok &= free.ravel()[side1] & free.ravel()[side2]
        rows.append(a[ok])
        cols.append(b[ok])
        lengths.append(np.full(ok.sum(), np.hypot(oy * dy, ox * dx)))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(lengths)
    graph = sp.coo_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(ny * nx,) * 2)
    return graph.tocsr()


def _shifted(index: np.ndarray, sy: int, sx: int, oy: int, ox: int) -> np.ndarray:
    """Flat indices of the cells at offset (sy, sx) from each cell that has a neighbour
    at offset (oy, ox) inside the grid."""
    ny, nx = index.shape
    y0, y1 = 0, ny - oy
    x0, x1 = max(0, -ox), nx - max(0, ox)
    return index[y0 + sy : y1 + sy, x0 + sx : x1 + sx].ravel()
