"""Tracking an unknown number of targets: one filter per found target plus a spare.

The paper keeps "always 1 extra filter that has not been assigned a target": it
stands for "some target not found yet", starts uniform, is updated by every
no-detection like the others, and is handed to the first detection of a new target
id, after which a fresh spare is made. The paper's fresh spare is uniform again
(``uniform``), which forgets every miss so far. Under its own assumptions (targets
independent, each uniform a priori, a miss evidence about every target alike) the
belief about a target still not found is the old spare's, so ``inherit`` starts the
fresh spare as a copy of it. Identities are perfect (the paper's assumption), so a
detection's target id picks its filter directly.
"""

from __future__ import annotations

import numpy as np

from activescout.maps.grid import FilterGrid
from activescout.tracking.filter import DEFAULT_ESTIMATOR, DEFAULT_MOTION_RULE, GridBayesFilter

#: The prior of a fresh spare filter: ``uniform`` (the paper's) or ``inherit`` (the old
#: spare's belief, so the misses so far count for the targets not found yet).
SPARE_PRIORS = ("uniform", "inherit")


class MultiTargetTracker:
    """Filters keyed by target id, always with one spare (the last row).

    Args:
        grid, kernel, detect_prob, detection_sigma_m, motion_rule, negative_update, support: as for
            :class:`~activescout.tracking.filter.GridBayesFilter`.
        spare_prior: one of :data:`SPARE_PRIORS`.
    """

    def __init__(
        self,
        grid: FilterGrid,
        kernel: np.ndarray,
        detect_prob: float = 0.95,
        detection_sigma_m: float | None = None,
        motion_rule: str = DEFAULT_MOTION_RULE,
        negative_update: str = "bayes",
        spare_prior: str = "uniform",
        support: np.ndarray | None = None,
    ) -> None:
        if spare_prior not in SPARE_PRIORS:
            raise ValueError(f"unknown spare prior {spare_prior!r}; choose one of "
                             f"{', '.join(SPARE_PRIORS)}")
        self.spare_prior = spare_prior
        self.bank = GridBayesFilter(grid, 1, kernel, detect_prob, detection_sigma_m,
                                    motion_rule, negative_update, support)
        self._row_of: dict[int, int] = {}
        self._row_ids: list[int | None] = [None]

    @property
    def row_target_ids(self) -> list[int | None]:
        """Target id of every filter row; ``None`` for the spare (always the last row)."""
        return list(self._row_ids)

    @property
    def found_ids(self) -> list[int]:
        """Target ids seen at least once, in the order they were found."""
        return [i for i in self._row_ids if i is not None]

    @property
    def spare_row(self) -> int:
        return len(self._row_ids) - 1

    def step(
        self,
        visibility: np.ndarray,
        detections: dict[int, np.ndarray] | None = None,
        predict: bool = True,
        rng: np.random.Generator | None = None,
    ) -> None:
        """One control step: predict every filter (unless ``predict`` is False), then
        update with this step's view.

        Args:
            visibility: (N,) in [0, 1] or bool, cells in view and not occluded.
            detections: target id -> detected position (2,) or (3,) metres.
            rng: for a ``reference`` negative update.
        """
        detections = detections or {}
        if predict:
            self.bank.predict()
        for target_id in sorted(detections):
            if target_id not in self._row_of:
                self._assign_spare(int(target_id))
        rows = {self._row_of[int(t)]: np.asarray(z, float) for t, z in detections.items()}
        self.bank.update(visibility, rows, rng)

    def rows_to_score(self, weights: np.ndarray, known_targets: int | None = None) -> np.ndarray:
        """The filter rows (F', N) a planner scores views against, from the bank's rows
        ``weights`` (F, N). With no known number of targets, all of them (the spare
        once). With ``known_targets`` every target not found yet has the spare's belief,
        so the spare counts once per such target, and not at all once all are found."""
        if known_targets is None:
            return weights
        missing = max(known_targets - len(self.found_ids), 0)
        spare = self.spare_row
        return np.concatenate([np.delete(weights, spare, axis=0),
                               np.repeat(weights[spare : spare + 1], missing, axis=0)])

    def move(self, transition) -> None:
        """Motion update of every filter by the targets' own (N, N) transition."""
        self.bank.move(transition)

    def estimates(self, target_ids, estimator: str = DEFAULT_ESTIMATOR) -> np.ndarray:
        """(m, 2) estimated positions (metres) of the given target ids: the ``estimator``
        (``mean`` or ``top500``) of a found target's filter, else of the spare (the best
        guess for a target never seen)."""
        means = self.bank.estimate(estimator)
        rows = [self._row_of.get(int(t), self.spare_row) for t in target_ids]
        return means[rows].reshape(len(rows), 2)

    def predicted_weights(self, steps: int) -> np.ndarray:
        """(F, N) the filters predicted ``steps`` motion steps ahead, rows as
        :attr:`row_target_ids`; the tracker is left as it is."""
        return self.bank.predicted(steps)

    def filter_weights(self) -> np.ndarray:
        """(F, N) weights, rows ordered as :attr:`row_target_ids`."""
        return self.bank.weights

    def _assign_spare(self, target_id: int) -> None:
        row = self.spare_row
        self._row_of[target_id] = row
        self._row_ids[row] = target_id
        # called before this step's update: the copy is the spare's prior, and it takes
        # this step's misses with the other rows
        inherited = self.bank.weights[row] if self.spare_prior == "inherit" else None
        self.bank.add_filter(inherited)
        self._row_ids.append(None)
