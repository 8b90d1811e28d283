"""A bank of grid Bayes filters over the filter grid, one row per target.

The weights are one ``(F, N)`` array: F filters over the N cells of a
:class:`~activescout.maps.FilterGrid` (flattened row-major over ``(ny, nx)``). Cells
inside buildings hold zero, every row sums to 1. Every operation works on the whole
bank at once (no loop over filters or cells).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from activescout.maps.grid import FilterGrid
from activescout.tracking.kernels import validate_kernel

#: Rows whose mass falls below this after an update are treated as all-zero.
_MIN_ROW_MASS = 1e-300


class GridBayesFilter:
    """F grid Bayes filters sharing one grid and one motion kernel.

    Args:
        grid: the filter grid (cell centres, inside-building mask).
        n_filters: initial number of filters F; each starts uniform over free cells.
        kernel: motion kernel over cell offsets (see :mod:`activescout.tracking.kernels`).
        detect_prob: p_d, probability of detecting a target in a visible cell.
        detection_sigma_m: standard deviation (metres) of the narrow Gaussian likelihood
            around a detection's position; default half the smaller cell side, so a
            detection lands on its own cell and, in part, the nearest neighbours.
    """

    def __init__(self, grid: FilterGrid, n_filters: int, kernel: np.ndarray,
                 detect_prob: float = 0.95, detection_sigma_m: float | None = None) -> None:
        if n_filters < 0:
            raise ValueError(f"n_filters must be >= 0, got {n_filters}")
        if not 0.0 < detect_prob <= 1.0:
            raise ValueError(f"detect_prob must be in (0, 1], got {detect_prob}")
        if not grid.free.any():
            raise ValueError("the filter grid has no free cell; every cell is inside a building")
        self.grid = grid
        self.kernel = validate_kernel(kernel)
        self.detect_prob = float(detect_prob)
        self.detection_sigma_m = (
            0.5 * min(grid.cell_size_m) if detection_sigma_m is None else float(detection_sigma_m)
        )
        if self.detection_sigma_m <= 0:
            raise ValueError(f"detection_sigma_m must be positive, got {detection_sigma_m}")
        self._free = grid.free.astype(np.float64)  # (N,)
        self._uniform = self._free / self._free.sum()
        self._weights = np.tile(self._uniform, (n_filters, 1))

    # --- state --------------------------------------------------------------------------

    @property
    def weights(self) -> np.ndarray:
        """(F, N) posterior weights; a read-only view."""
        view = self._weights.view()
        view.flags.writeable = False
        return view

    @property
    def n_filters(self) -> int:
        return self._weights.shape[0]

    def add_filter(self) -> int:
        """Append a filter with the uniform prior over free cells; returns its row."""
        self._weights = np.vstack([self._weights, self._uniform[None]])
        return self.n_filters - 1

    def estimate(self) -> np.ndarray:
        """(F, 2) posterior mean position of every filter, metres."""
        return self._weights @ self.grid.centres_m

    # --- Bayes steps --------------------------------------------------------------------

    def predict(self) -> None:
        """Motion update: convolve every filter with the kernel (mass that leaves the grid
        is lost), zero the cells inside buildings, renormalise."""
        if self.n_filters == 0:
            return
        ny, nx = self.grid.shape
        images = self._weights.reshape(-1, ny, nx)
        # A (1, k, k) kernel convolves each filter image on its own, in one call.
        moved = ndimage.convolve(images, self.kernel[None], mode="constant", cval=0.0)
        self._weights = moved.reshape(self.n_filters, -1) * self._free
        self._normalise(no_mass=np.broadcast_to(self._uniform, self._weights.shape))

    def update(self, visibility: np.ndarray,
               detections: dict[int, np.ndarray] | None = None) -> None:
        """Measurement update of every filter.

        Args:
            visibility: (N,) probability in [0, 1] (or bool) that a target in each cell
                would be in view and not occluded this step.
            detections: filter row -> detected target position, (2,) or (3,) metres
                (only x, y are used). Rows without a detection get the no-detection
                likelihood ``1 - p_d v``; a row with a detection at z gets
                ``p_d N(cell centre; z, sigma^2)``. Cells not seen have likelihood 1.
        """
        visibility = np.asarray(visibility, dtype=np.float64)
        if visibility.shape != (self.grid.n_cells,):
            raise ValueError(
                f"visibility must have shape ({self.grid.n_cells},), got {visibility.shape}"
            )
        if np.any(visibility < 0) or np.any(visibility > 1):
            raise ValueError("visibility must lie in [0, 1]")
        detections = detections or {}
        rows = np.fromiter(detections, dtype=int, count=len(detections))
        if np.any((rows < 0) | (rows >= self.n_filters)):
            raise ValueError(f"detection rows {rows.tolist()} outside 0..{self.n_filters - 1}")
        miss = 1.0 - self.detect_prob * visibility  # (N,)
        hit = np.ones(self.n_filters, dtype=bool)
        hit[rows] = False
        self._weights[hit] *= miss
        fallback = np.tile(self._uniform, (self.n_filters, 1))
        if len(rows):
            xy = np.array([np.asarray(detections[r], float)[:2] for r in rows])  # (D, 2)
            like = self._detection_likelihood(xy)  # (D, N)
            self._weights[rows] *= like
            # A detection where the prior had no mass (e.g. a target the filter wrongly
            # ruled out) restarts that filter at the detection.
            fallback[rows] = like / like.sum(axis=1, keepdims=True)
        self._normalise(no_mass=fallback)

    # --- helpers ------------------------------------------------------------------------

    def _detection_likelihood(self, xy_m: np.ndarray) -> np.ndarray:
        """(D, N) likelihood ``p_d N(c; z, sigma^2)`` over free cells for D detections.

        A detection farther than the Gaussian's reach from every free cell (it would
        underflow to zero) falls back to the nearest free cell."""
        d2 = ((self.grid.centres_m[None] - xy_m[:, None]) ** 2).sum(-1)  # (D, N)
        d2_free = np.where(self._free > 0, d2, np.inf)
        # Shift by the nearest free cell's distance: the likelihood is only needed up to a
        # factor per detection, and the shift keeps the nearest cell at exp(0) = 1.
        shifted = d2_free - d2_free.min(axis=1, keepdims=True)
        return self.detect_prob * np.exp(-0.5 * shifted / self.detection_sigma_m**2)

    def _normalise(self, no_mass: np.ndarray) -> None:
        """Rows to sum 1; a row with (numerically) no mass left is reset to ``no_mass``."""
        mass = self._weights.sum(axis=1)
        empty = ~(mass > _MIN_ROW_MASS) | ~np.isfinite(mass)
        self._weights[~empty] /= mass[~empty, None]
        self._weights[empty] = no_mass[empty]
