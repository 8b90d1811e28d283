"""A bank of grid Bayes filters over the filter grid, one row per target.

The weights are one ``(F, N)`` array: F filters over the N cells of a
:class:`~activescout.maps.FilterGrid` (flattened row-major over ``(ny, nx)``). Cells
inside buildings hold zero (and every cell off the filters' ``support``, where one is
given: "free" below means on it), every row sums to 1. Every operation works on the whole
bank at once (no loop over filters or cells).

Motion rules (:data:`MOTION_RULES`, one predict step = one application of the kernel):

* ``mass-keeping`` (default): a target cannot enter a building, so the kernel mass that
  leaves a source cell s is shared among the free cells it reaches only: the kernel is
  renormalised per source cell, ``w' = free * conv(w / Z, K)`` with
  ``Z(s) = sum_d K(d) free(s + d) = correlate(free, K)(s)``, the free mass the kernel of
  s reaches (cells off the grid count as not free, so no mass leaves the grid). A free
  cell whose kernel reaches no free cell keeps its mass. Nothing is lost to buildings
  and nothing is pushed towards open space: a cell with a building beside it passes
  its whole mass on, as a cell in an open square does.
* ``masked``: convolve, zero the cells inside buildings, renormalise the row. The mass
  a cell sends into buildings is lost, and the renormalisation hands it to every cell in
  proportion to its weight, i.e. mostly to the open areas that lost little.
* ``unmasked``: convolve, renormalise, no building mask (the paper's reference code):
  mass walks into buildings and stays there until an update or a step moves it out.

Negative updates (:data:`NEGATIVE_UPDATES`): ``bayes`` (default) multiplies every
visible cell by the exact no-detection likelihood ``1 - p_d v`` and a detection by its
Gaussian likelihood; ``reference`` copies the reference code (``pf.py: update_weights``):
one Binomial(10, 0.05) draw per cell, shared by all filters, zeroes the visible cells
where it is > 0 (about 40 % of them), and a detection sets the weight of its cell to
``1 - draw / 10`` without touching the rest.

Estimators (:data:`ESTIMATORS`): ``mean``, the posterior mean over all cells (the
paper's text), which minimises the expected squared error; ``top500``, the weighted
mean of the 500 highest-weight cells, renormalised (the paper's reference code); and
``median``, the posterior's spatial (geometric) median, which minimises the expected
distance, the quantity Table II averages: for a posterior split between two places it
sits at the heavier one instead of between them.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from activescout.maps.grid import FilterGrid
from activescout.selection import k_smallest
from activescout.tracking.kernels import validate_kernel

#: Rows whose mass falls below this after an update are treated as all-zero.
_MIN_ROW_MASS = 1e-300

NEGATIVE_UPDATES = ("bayes", "reference")
#: The reference's noisy observation: Binomial(trials, p) / trials per cell.
_REFERENCE_TRIALS, _REFERENCE_P = 10, 0.05
MOTION_RULES = ("mass-keeping", "masked", "unmasked")
DEFAULT_MOTION_RULE = "mass-keeping"
#: Where the filters put a target (the episode's ``filter_cells``): every ``free`` cell
#: (the paper's grid) or the ``walkable`` ones, where targets are drawn and walk.
FILTER_CELLS = ("free", "walkable")
#: Cells of the ``top500`` estimator.
TOP_CELLS = 500
ESTIMATORS = ("mean", "top500", "median")
#: Most Weiszfeld iterations of the ``median`` estimator (started at the mean, it stops
#: once no estimate moves 0.1 m).
MEDIAN_ITERATIONS = 50
DEFAULT_ESTIMATOR = "mean"


def spatial_median(weights: np.ndarray, points_m: np.ndarray,
                   iterations: int = MEDIAN_ITERATIONS, tol_m: float = 0.1) -> np.ndarray:
    """(F, 2) the point minimising sum_c w_fc |x_c - m_f| for every row of ``weights``
    (F, N) over ``points_m`` (N, 2), by Weiszfeld's iteration from the weighted mean, all
    rows at once, until no estimate moves more than ``tol_m``. A point within 1e-6 m of
    the estimate is given that distance, which keeps the step finite when the median
    lands on a cell centre."""
    points_sq = (points_m**2).sum(axis=1)  # |x|^2 - 2 x.m + |m|^2: no (F, N, 2) temporary
    estimate = weights @ points_m
    for _ in range(iterations):
        distance_sq = points_sq - 2.0 * (estimate @ points_m.T)
        distance_sq += (estimate**2).sum(axis=1, keepdims=True)
        pull = weights / np.sqrt(np.maximum(distance_sq, 1e-12))
        total = pull.sum(axis=1, keepdims=True)
        moved = np.divide(pull @ points_m, total, out=estimate.copy(), where=total > 0)
        step_m = np.abs(moved - estimate).max(initial=0.0)
        estimate = moved
        if step_m < tol_m:
            break
    return estimate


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
        motion_rule: how :meth:`predict` treats buildings, one of :data:`MOTION_RULES`.
        negative_update: how :meth:`update` treats what was seen, :data:`NEGATIVE_UPDATES`.
        support: (N,) bool, the cells a target can be in, a subset of the free cells
            (e.g. :attr:`~activescout.maps.city.CityMap.walkable`); default every free
            cell. The priors, the motion step and the detection likelihood stay on it.
    """

    def __init__(self, grid: FilterGrid, n_filters: int, kernel: np.ndarray,
                 detect_prob: float = 0.95, detection_sigma_m: float | None = None,
                 motion_rule: str = DEFAULT_MOTION_RULE,
                 negative_update: str = "bayes", support: np.ndarray | None = None) -> None:
        if negative_update not in NEGATIVE_UPDATES:
            raise ValueError(f"unknown negative update {negative_update!r}; choose one of "
                             f"{', '.join(NEGATIVE_UPDATES)}")
        if motion_rule not in MOTION_RULES:
            raise ValueError(
                f"unknown motion rule {motion_rule!r}; choose one of {', '.join(MOTION_RULES)}"
            )
        if n_filters < 0:
            raise ValueError(f"n_filters must be >= 0, got {n_filters}")
        if not 0.0 < detect_prob <= 1.0:
            raise ValueError(f"detect_prob must be in (0, 1], got {detect_prob}")
        support = grid.free if support is None else np.asarray(support, dtype=bool)
        if support.shape != grid.free.shape or (support & ~grid.free).any():
            raise ValueError(f"the filters' support must be a subset of the grid's "
                             f"{grid.free.shape[0]} free cells")
        if not support.any():
            raise ValueError("the filter grid has no free cell; every cell is inside a building")
        self.grid = grid
        self.kernel = validate_kernel(kernel)
        self.detect_prob = float(detect_prob)
        self.detection_sigma_m = (
            0.5 * min(grid.cell_size_m) if detection_sigma_m is None else float(detection_sigma_m)
        )
        if self.detection_sigma_m <= 0:
            raise ValueError(f"detection_sigma_m must be positive, got {detection_sigma_m}")
        self.motion_rule = motion_rule
        self.negative_update = negative_update
        self._free = support.astype(np.float64)  # (N,) where a target can be
        self._uniform = self._free / self._free.sum()
        self._weights = np.tile(self._uniform, (n_filters, 1))
        self._reach, self._stuck = self._free_reach()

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

    def add_filter(self, prior: np.ndarray | None = None) -> int:
        """Append a filter with ``prior`` (N,), by default the uniform prior over free
        cells; returns its row."""
        row = self._uniform if prior is None else np.asarray(prior, dtype=np.float64)
        if row.shape != self._uniform.shape:
            raise ValueError(f"a prior needs {self._uniform.shape[0]} cells, got {row.shape}")
        self._weights = np.vstack([self._weights, row[None]])
        return self.n_filters - 1

    def estimate(self, estimator: str = DEFAULT_ESTIMATOR) -> np.ndarray:
        """(F, 2) position estimate of every filter, metres: the posterior mean
        (``mean``) or the renormalised mean of the :data:`TOP_CELLS` heaviest cells
        (``top500``)."""
        if estimator == "mean":
            return self._weights @ self.grid.centres_m
        if estimator == "median":
            return spatial_median(self._weights, self.grid.centres_m)
        if estimator != "top500":
            raise ValueError(
                f"unknown estimator {estimator!r}; choose one of {', '.join(ESTIMATORS)}"
            )
        k = min(TOP_CELLS, self.grid.n_cells)
        top = k_smallest(-self._weights, k)  # (F, k) heaviest cells, the same on every CPU
        w = np.take_along_axis(self._weights, top, axis=1)
        mass = w.sum(axis=1, keepdims=True)
        w = np.divide(w, mass, out=np.full_like(w, 1.0 / k), where=mass > 0)
        return np.einsum("fk,fkd->fd", w, self.grid.centres_m[top])

    # --- Bayes steps --------------------------------------------------------------------

    def predict(self) -> None:
        """Motion update of every filter by :attr:`motion_rule` (module docstring)."""
        if self.n_filters == 0:
            return
        self._weights = self._moved(self._weights)
        self._normalise(no_mass=np.broadcast_to(self._uniform, self._weights.shape))

    def move(self, transition) -> None:
        """Motion update of every filter by a given (N, N) transition matrix, dense or
        scipy sparse, rows the source cells: ``w' = w T``."""
        if transition.shape != (self.grid.n_cells, self.grid.n_cells):
            raise ValueError(f"transition must be ({self.grid.n_cells}, {self.grid.n_cells}), "
                             f"got {transition.shape}")
        if self.n_filters == 0:
            return
        self._weights = np.asarray((transition.T @ self._weights.T).T)
        self._normalise(no_mass=np.broadcast_to(self._uniform, self._weights.shape))

    def predicted(self, steps: int) -> np.ndarray:
        """(F, N) the weights after ``steps`` motion updates with nothing seen, leaving
        the filters as they are (what the planner scores a view made later against)."""
        weights = self._weights.copy()
        for _ in range(int(steps)):
            weights = self._moved(weights)
            mass = weights.sum(axis=1, keepdims=True)
            weights = np.where(mass > _MIN_ROW_MASS, weights / np.maximum(mass, _MIN_ROW_MASS),
                               self._uniform)
        return weights

    def _moved(self, weights: np.ndarray) -> np.ndarray:
        """(F, N) -> (F, N) one application of the motion rule, before normalising."""
        if self.motion_rule == "mass-keeping":
            moved = self._convolve(weights / self._reach)  # 0 in buildings and stuck cells
            return moved * self._free + weights * self._stuck
        moved = self._convolve(weights)
        return moved * self._free if self.motion_rule == "masked" else moved

    def update(self, visibility: np.ndarray,
               detections: dict[int, np.ndarray] | None = None,
               rng: np.random.Generator | None = None) -> None:
        """Measurement update of every filter.

        Args:
            visibility: (N,) probability in [0, 1] (or bool) that a target in each cell
                would be in view and not occluded this step.
            detections: filter row -> detected target position, (2,) or (3,) metres
                (only x, y are used). Rows without a detection get the no-detection
                likelihood ``1 - p_d v``; a row with a detection at z gets
                ``p_d N(cell centre; z, sigma^2)``. Cells not seen have likelihood 1.
            rng: draws the ``reference`` negative update's noise (needed by it only).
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
        if self.negative_update == "reference":
            if rng is None:
                raise ValueError("the reference negative update needs an rng")
            self._reference_update(visibility, detections, rows, rng)
            return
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

    def _reference_update(self, visibility, detections, rows, rng) -> None:
        draw = rng.binomial(_REFERENCE_TRIALS, _REFERENCE_P, size=self.grid.n_cells)
        self._weights[:, (visibility > 0.5) & (draw > 0)] = 0.0
        if len(rows):
            xy = np.array([np.asarray(detections[r], float)[:2] for r in rows])
            cells = self.grid.cell_of(xy)
            self._weights[rows, cells] = 1.0 - draw[cells] / _REFERENCE_TRIALS
        fallback = np.tile(self._uniform, (self.n_filters, 1))
        self._normalise(no_mass=fallback)

    # --- helpers ------------------------------------------------------------------------

    def _convolve(self, weights: np.ndarray) -> np.ndarray:
        """(F, N) -> (F, N): every row's image convolved with the kernel, mass sent off
        the grid dropped; a (1, k, k) kernel convolves each image on its own, in one call."""
        ny, nx = self.grid.shape
        images = weights.reshape(-1, ny, nx)
        moved = ndimage.convolve(images, self.kernel[None], mode="constant", cval=0.0)
        return moved.reshape(len(weights), -1)

    def _free_reach(self) -> tuple[np.ndarray, np.ndarray]:
        """``(reach, stuck)``, both (N,): the free mass ``Z(s)`` the kernel of each free
        cell s reaches (``inf`` in buildings and where it is 0, so that ``w / reach`` is 0
        there), and 1.0 on the free cells whose kernel reaches no free cell.

        ``convolve`` sends the mass of s to ``s + d`` with weight ``K[c + d]``, so
        ``Z(s) = sum_d K[c + d] free(s + d)``, which is ``correlate(free, K)``."""
        ny, nx = self.grid.shape
        free = self._free.reshape(ny, nx)
        reach = ndimage.correlate(free, self.kernel, mode="constant", cval=0.0).ravel()
        reached = (reach > 1e-12) & (self._free > 0)
        stuck = ((self._free > 0) & ~reached).astype(np.float64)
        return np.where(reached, reach, np.inf), stuck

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
