"""Planning objectives over the target filters: detection information, MAP, random.

Shapes: ``weights`` (F, N) posterior of F filters over N grid cells (rows sum to 1);
``visibility`` (C, N) the probability in [0, 1] that a target in each cell would be in
view of candidate C (for the planner: the union over the final yaw turn, averaged
over the candidate's pose particles). Both exact objectives are two matrix products,
so 100 candidates x 5 filters x 8000 cells cost a few milliseconds.

An :class:`Objective` is what a scout policy's second half names (``gt-mi``: the
``mi`` objective over the known map); :data:`OBJECTIVES` is the registry:

* ``mi``: the exact mutual information of the detect / no-detect outcome, plus the
  belief's scene information; drawn in proportion to the score (the paper).
* ``map``: the expected number of detections, argmax (the paper's greedy baseline).
* ``var``: the expected reduction of each filter's posterior variance (m^2) by the
  detect / no-detect outcome, argmax: the one-step Bayes risk of the squared
  tracking error, the quantity Table II measures (:func:`expected_variance_reduction`).
* ``random``: no score, a uniform draw among the candidates: the floor every
  information claim must beat, and what the reference code's GTmap+MI amounts to.
* ``reference-mi`` / ``reference-map``: the reference code's scores
  (``scripts/agents.py: hallucinate``), for the ``reference`` preset. Its MI is
  ``H(w) - H(p(z|theta)) / N``, the filter's entropy minus the entropy of one noisy
  detection image divided by the number of cells, so candidates differ by ~1e-4 and its
  two-stage softmax (:func:`reference_choice`) is uniform to 5 digits; its MAP is the
  argmax of ``sum_n log(w_n p(z|theta)_n + 1e-6) / N``, a coverage-like score.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def binary_entropy(p: np.ndarray) -> np.ndarray:
    """h(p) = -p ln p - (1-p) ln(1-p) in **nats**, with h(0) = h(1) = 0."""
    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log(p) + (1.0 - p) * np.log1p(-p))
    return np.nan_to_num(h, nan=0.0)


def detection_information(weights: np.ndarray, visibility: np.ndarray, detect_prob: float,
                          false_alarm_prob: float = 1e-3) -> np.ndarray:
    """(C, F) mutual information (nats) between each filter's target position and the
    binary detect / no-detect outcome at each candidate.

    With ``q_c = p_d v_c + p_f (1 - v_c)`` the probability of a detection when the
    target is in cell c, the exact information of a binary observation is
    ``I = h(sum_c w_c q_c) - sum_c w_c h(q_c)`` (docs/design.md, "Detection information").
    """
    weights, visibility = _check(weights, visibility)
    _check_prob(detect_prob, "detect_prob")
    _check_prob(false_alarm_prob, "false_alarm_prob")
    p_detect = np.empty((len(visibility), len(weights)))
    expected_h = np.empty_like(p_detect)
    # Blocks of candidates, in place: the (C, N) temporaries of a one-shot expression
    # (100 x 8000 doubles each) fall out of cache and cost 5x more than the arithmetic.
    for i in range(0, len(visibility), _ROWS):
        q = visibility[i : i + _ROWS] * (detect_prob - false_alarm_prob)
        q += false_alarm_prob
        p_detect[i : i + _ROWS] = (weights @ q.T).T
        expected_h[i : i + _ROWS] = (weights @ _entropy_inplace(q).T).T
    # I >= 0 exactly (Jensen); clip the rounding error.
    return np.maximum(binary_entropy(p_detect) - expected_h, 0.0)


#: Candidates per block in :func:`detection_information` (8 x 8000 doubles = 0.5 MB).
_ROWS = 8


def _entropy_inplace(q: np.ndarray) -> np.ndarray:
    """Binary entropy (nats) of q, using q as scratch space. q is clipped into (0, 1)
    so that 0 log 0 and 1 log 1 come out as 0 (to about 4e-15)."""
    np.clip(q, 1e-300, 1.0 - 2.0**-53, out=q)
    h = np.log(q)
    h *= q  # q log q
    log_rest = np.log1p(-q)
    q -= 1.0
    log_rest *= q  # -(1 - q) log(1 - q)
    h -= log_rest  # q log q + (1 - q) log(1 - q)
    return np.negative(h, out=h)


def expected_detections(weights: np.ndarray, visibility: np.ndarray,
                        detect_prob: float) -> np.ndarray:
    """(C, F) expected number of detections of each filter's target at each candidate:
    posterior mass in view times p_d (the greedy "MAP" baseline of the paper)."""
    weights, visibility = _check(weights, visibility)
    _check_prob(detect_prob, "detect_prob")
    # (F, N) @ (N, C) is the faster orientation for numpy's BLAS here (C >> F).
    return detect_prob * (weights @ visibility.T).T


def expected_variance_reduction(weights: np.ndarray, visibility: np.ndarray,
                                detect_prob: float, false_alarm_prob: float,
                                cells_xy_m: np.ndarray) -> np.ndarray:
    """(C, F) expected reduction (m^2) of the trace of each filter's posterior covariance
    by the binary detect / no-detect outcome at each candidate.

    By the law of total variance the expected posterior variance is the prior variance
    minus the variance of the posterior mean over the outcomes, so with ``q_c`` as in
    :func:`detection_information`, ``Q = sum_c w_c q_c`` and ``S = sum_c w_c q_c x_c``
    the reduction is ``|S - Q mu|^2 / (Q (1 - Q))`` (docs/design.md, "Expected variance
    reduction"): large when the view splits the mass into parts far apart, zero when it
    sees all of it or none.
    """
    weights, visibility = _check(weights, visibility)
    _check_prob(detect_prob, "detect_prob")
    _check_prob(false_alarm_prob, "false_alarm_prob")
    cells_xy_m = np.asarray(cells_xy_m, dtype=np.float64)
    if cells_xy_m.shape != (weights.shape[1], 2):
        raise ValueError(f"cells_xy_m must be (N, 2) = ({weights.shape[1]}, 2), "
                         f"got {cells_xy_m.shape}")
    n_filters = len(weights)
    mean_xy = weights @ cells_xy_m  # (F, 2)
    # One product for Q and both coordinates of S: rows [w, w x, w y] of every filter.
    moments = np.concatenate([weights, weights * cells_xy_m[:, 0], weights * cells_xy_m[:, 1]])
    out = np.empty((len(visibility), n_filters))
    for i in range(0, len(visibility), _ROWS):
        q = visibility[i : i + _ROWS] * (detect_prob - false_alarm_prob)
        q += false_alarm_prob
        m = moments @ q.T  # (3F, rows)
        p_detect = m[:n_filters]
        dx = m[n_filters : 2 * n_filters] - p_detect * mean_xy[:, :1]
        dy = m[2 * n_filters :] - p_detect * mean_xy[:, 1:]
        spread = p_detect * (1.0 - p_detect)
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = np.where(spread > 1e-12, (dx**2 + dy**2) / spread, 0.0)
        out[i : i + _ROWS] = gain.T
    return np.maximum(out, 0.0)


def reference_detection_images(visibility: np.ndarray, rng: np.random.Generator,
                                trials: int = 10, false_prob: float = 0.05) -> np.ndarray:
    """(C, N) the reference code's ``p(z|theta)`` of each candidate: a Binomial(``trials``,
    ``false_prob``) / ``trials`` draw per cell, flipped to ``1 - draw`` on visible cells,
    normalised over the cells; all zero for a candidate that sees nothing."""
    visibility = np.atleast_2d(np.asarray(visibility, dtype=np.float64))
    z = rng.binomial(trials, false_prob, size=visibility.shape) / trials
    z = np.where(visibility > 0.5, 1.0 - z, z)
    sees = (visibility > 0.5).any(axis=1, keepdims=True)
    total = z.sum(axis=1, keepdims=True)
    return np.where(sees & (total > 0), z / np.where(total > 0, total, 1.0), 0.0)


def _reference_entropy(p: np.ndarray) -> np.ndarray:
    """The reference code's entropy along the last axis, ``-sum (p + 1e-6) ln(p + 1e-6)``."""
    q = np.asarray(p, dtype=np.float64) + 1e-6
    return -(q * np.log(q)).sum(axis=-1)


def reference_information(weights: np.ndarray, visibility: np.ndarray,
                          rng: np.random.Generator) -> np.ndarray:
    """(C, F) the reference code's "mutual information" ``H(w_f) - H(p_c(z|theta)) / N``."""
    weights, visibility = _check(weights, visibility)
    images = reference_detection_images(visibility, rng)
    n_cells = weights.shape[1]
    return _reference_entropy(weights)[None, :] - _reference_entropy(images)[:, None] / n_cells


def reference_map(weights: np.ndarray, visibility: np.ndarray,
                  rng: np.random.Generator) -> np.ndarray:
    """(C, F) the reference code's MAP score ``sum_n log(w_fn p_c(z|theta)_n + 1e-6) / N``."""
    weights, visibility = _check(weights, visibility)
    images = reference_detection_images(visibility, rng)
    out = np.empty((len(images), len(weights)))
    for f, w in enumerate(weights):  # (C, N) at a time: a few filters
        out[:, f] = np.log(images * w[None] + 1e-6).sum(axis=1) / weights.shape[1]
    return out


def reference_choice(terms: np.ndarray, rng: np.random.Generator) -> int:
    """The reference code's two-stage softmax over (C, F) per-filter scores: for each
    filter a candidate drawn with p ∝ exp(score), then one of those drawn with p ∝
    exp(its score)."""
    terms = np.atleast_2d(np.asarray(terms, dtype=np.float64))
    per_filter = np.exp(terms - terms.max(axis=0, keepdims=True))
    per_filter /= per_filter.sum(axis=0, keepdims=True)
    picks = np.array([rng.choice(len(terms), p=per_filter[:, f]) for f in range(terms.shape[1])])
    picked = terms[picks, np.arange(terms.shape[1])]
    across = np.exp(picked - picked.max())
    return int(picks[rng.choice(len(picks), p=across / across.sum())])


@dataclass(frozen=True)
class Objective:
    """How candidates are scored: per-filter detection terms (C, F), whether the
    belief's scene information is added, and the choice rule used by default."""

    name: str
    choice_rule: str
    scene_terms: bool
    needs_visibility: bool = True

    def detection_terms(self, weights: np.ndarray, visibility: np.ndarray,
                        detect_prob: float, false_alarm_prob: float,
                        rng: np.random.Generator,
                        cells_xy_m: np.ndarray | None = None) -> np.ndarray:
        """(C, F) per-filter scores; ``cells_xy_m`` (N, 2) are the cell centres, for the
        objectives that measure distances."""
        raise NotImplementedError


class MutualInformation(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return detection_information(weights, visibility, detect_prob, false_alarm_prob)


class ExpectedDetections(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return expected_detections(weights, visibility, detect_prob)


class VarianceReduction(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        if cells_xy_m is None:
            raise ValueError("the var objective needs the cell centres (cells_xy_m)")
        return expected_variance_reduction(weights, visibility, detect_prob,
                                           false_alarm_prob, cells_xy_m)


class NoScore(Objective):
    """All candidates score 0; the default ``argmax`` breaks the tie uniformly. The
    planner renders no view for it (``needs_visibility`` is False)."""

    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return np.zeros((len(np.atleast_2d(visibility)), len(np.atleast_2d(weights))))


class ReferenceInformation(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return reference_information(weights, visibility, rng)


class ReferenceMap(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return reference_map(weights, visibility, rng)


#: Objectives by name (the part of a scout policy after the belief: ``gt-mi`` -> ``mi``).
OBJECTIVES: dict[str, Objective] = {
    o.name: o
    for o in (
        MutualInformation("mi", "proportional", scene_terms=True),
        ExpectedDetections("map", "argmax", scene_terms=False),
        VarianceReduction("var", "argmax", scene_terms=False),
        NoScore("random", "argmax", scene_terms=False, needs_visibility=False),
        ReferenceInformation("reference-mi", "reference-softmax", scene_terms=True),
        ReferenceMap("reference-map", "argmax", scene_terms=False),
    )
}


def _check(weights: np.ndarray, visibility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    weights = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    visibility = np.atleast_2d(np.asarray(visibility, dtype=np.float64))
    if weights.ndim != 2 or visibility.ndim != 2 or weights.shape[1] != visibility.shape[1]:
        raise ValueError(
            f"weights (F, N) and visibility (C, N) must share N; got {weights.shape} and "
            f"{visibility.shape}"
        )
    return weights, visibility


def _check_prob(p: float, name: str) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], got {p}")
