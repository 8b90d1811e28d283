"""What a view costs in the targets' next move: active targets run from what was seen.

An ``active`` target (targets.ActiveHiding) picks its goal at the start of each planning
step among the cells nearest to it that no scout has seen since the last reset of the
seen buffer. A view therefore does two things: its detect / no-detect outcome sharpens
the filters now (the detection information), and the cells it adds to the seen buffer
send the targets near them farther at the next planning step, which widens the filters
again. :func:`flight_cost` measures the second in the same unit as the first (nats), for
a tracker that knows the targets' rule (``hiding_model``): how much wider, in space, the
filters are after the targets' next move because the view's cells are seen, expected
over the view's outcome. The planner subtracts it, weighted by ``flight_cost``
(docs/design.md, "Flight cost").

Width is the entropy of the Gaussian with a filter's covariance (``0.5 log det``, with a
cell's own spread added so that a filter on one cell is finite), not the entropy over
cells: the hiding move gathers mass onto the unseen cells, so more seen cells make the
filters' cell entropy fall while the targets scatter farther, to the seen region's edges
in every direction, which is what the tracking error feels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from activescout.planning.objectives import outcome_masses

#: ``motion(seen (N,) bool) -> (N, N)`` sparse: where a target in cell s stands after its
#: next move given the seen buffer (targets.ActiveHiding.transition)
MotionFn = Callable[[np.ndarray], object]

#: a candidate's particle-averaged visibility above this marks a cell as seen by its leg
SEEN_THRESHOLD = 0.5


@dataclass(frozen=True)
class FlightModel:
    """The targets' next move as the planner predicts it: the seen buffer as it stands
    when the views are planned, and the rule that moves the targets given a buffer."""

    seen: np.ndarray  # (N,) bool
    motion: MotionFn
    cells_xy_m: np.ndarray  # (N, 2) the filter cells' centres
    cell_size_m: tuple[float, float]


def flight_cost(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
                model: FlightModel, detect_prob: float,
                false_alarm_prob: float = 1e-3) -> np.ndarray:
    """(C, F) nats: for each candidate view (visibility (C, N)) and filter (weights
    (F, N)), how much the filter's spatial width (:func:`spread_entropy`) grows in the
    targets' next move because the cells the view sees (visibility above
    :data:`SEEN_THRESHOLD`) join the seen buffer, expected over the view's detect /
    no-detect outcome:

        sum_z P(z) [G(T_c^T w_z) - G(T_0^T w_z)],

    with ``w_z`` the filter after outcome z, ``T_0`` the move given the buffer and the
    views ``chosen`` (m, N) other scouts already take this step, ``T_c`` the move given
    those and the candidate's cells. Not clipped: a view may also narrow a filter (a
    wide one whose mass its cells push together)."""
    weights = np.asarray(weights, dtype=np.float64)
    visibility = np.asarray(visibility, dtype=np.float64)
    chosen = np.asarray(chosen, dtype=np.float64).reshape(-1, weights.shape[1])
    base = model.seen | (chosen > SEEN_THRESHOLD).any(axis=0)
    stay = model.motion(base)
    cost = np.empty((len(visibility), len(weights)))
    for c, view in enumerate(visibility):  # one move per candidate: its own seen cells
        # (F, 2, N) each filter's mass times the likelihood of a detect, of a miss: the
        # posterior w_z unnormalised (spread_entropy normalises), P(z) its sum
        masses = outcome_masses(weights, view[None], detect_prob, false_alarm_prob)
        moved = model.motion(base | (view > SEEN_THRESHOLD))
        cost[c] = sum(masses[:, z].sum(axis=1) * (_moved_spread(moved, masses[:, z], model)
                                                  - _moved_spread(stay, masses[:, z], model))
                      for z in range(2))
    return cost


def _moved_spread(transition, weights: np.ndarray, model: FlightModel) -> np.ndarray:
    """(F,) :func:`spread_entropy` of each filter row after ``transition``."""
    moved = np.asarray((transition.T @ weights.T).T)
    return spread_entropy(moved, model.cells_xy_m, model.cell_size_m)


def spread_entropy(weights: np.ndarray, cells_xy_m: np.ndarray,
                   cell_size_m: tuple[float, float]) -> np.ndarray:
    """(F,) nats: ``0.5 log det`` of each filter's (F, N) 2-D covariance in m^2, a cell's
    uniform spread (size^2 / 12 per axis) added: the entropy of the Gaussian with that
    covariance, less its constant ``log(2 pi e)``."""
    weights = weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-300)
    mean = weights @ cells_xy_m  # (F, 2)
    second = np.einsum("fn,ni,nj->fij", weights, cells_xy_m, cells_xy_m)
    cov = second - mean[:, :, None] * mean[:, None, :]
    cov = cov + np.diag(np.square(cell_size_m) / 12.0)
    return 0.5 * np.linalg.slogdet(cov)[1]
