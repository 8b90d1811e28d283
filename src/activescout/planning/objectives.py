"""Planning objectives over the target filters: detection information, MAP, random.

Shapes: ``weights`` (F, N) posterior of F filters over N grid cells (rows sum to 1);
``visibility`` (C, N) the probability in [0, 1] that a target in each cell would be in
view of candidate C (for the planner: the union over the final yaw turn and the
turns scored along the leg, averaged over the candidate's pose particles). Both exact
objectives are two matrix products, so 100 candidates x 5 filters x 8000 cells cost a
few milliseconds.

An :class:`Objective` is what a scout policy's second half names (``gt-mi``: the
``mi`` objective over the known map); :data:`OBJECTIVES` is the registry:

* ``mi``: the exact mutual information of the detect / no-detect outcome, plus the
  belief's scene information; argmax (the paper draws in proportion to the score:
  ``choice = "proportional"``).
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


# --- the joint observation of several scouts' views ---------------------------------------


def outcome_likelihoods(chosen_q: np.ndarray) -> np.ndarray:
    """(2^m, N) the probability of every joint detect / no-detect outcome of m views with
    per-cell detection probabilities ``chosen_q`` (m, N), given the target in each cell
    (the views' outcomes are independent given the cell)."""
    likelihoods = np.ones((1, chosen_q.shape[1]))
    for q in chosen_q:
        likelihoods = np.concatenate([likelihoods * q, likelihoods * (1.0 - q)])
    return likelihoods


def outcome_masses(weights: np.ndarray, chosen: np.ndarray, detect_prob: float,
                   false_alarm_prob: float) -> np.ndarray:
    """(F, M, N) each filter's mass times the likelihood of each of the M = 2^m joint
    outcomes of the chosen views (m, N)."""
    return weights[:, None, :] * outcome_likelihoods(
        false_alarm_prob + (detect_prob - false_alarm_prob) * chosen)[None]


def _split(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
           detect_prob: float, false_alarm_prob: float):
    """Per filter f, outcome o of the chosen views and candidate c: the filter's mass
    times the outcome's likelihood (F, M, N), P(o, z_c = 1) (F, M, C), P(o) (F, M) and the
    candidates' detection probabilities q (C, N)."""
    q = false_alarm_prob + (detect_prob - false_alarm_prob) * visibility
    masses = outcome_masses(weights, chosen, detect_prob, false_alarm_prob)
    f, m, n = masses.shape
    # one 2-D product, (C, N) @ (N, F M): numpy's BLAS takes this orientation ~15x faster
    # than (F M, N) @ q.T, whose right operand is a transposed view
    p_detect = (q @ masses.reshape(f * m, n).T).T.reshape(f, m, len(q))
    return masses, p_detect, masses.sum(axis=2), q


def joint_information_gain(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
                           detect_prob: float, false_alarm_prob: float) -> np.ndarray:
    """(C, F) nats: I(X; Z_chosen, z_c) - I(X; Z_chosen) for each candidate view c
    (visibility (C, N)) after the views ``chosen`` (m, N). The outcomes are independent
    given X, so H(Z | X) adds the candidate's own noise entropy ``sum_n w_n h(q_cn)``, and
    the gain is ``H(Z_chosen, z_c) - H(Z_chosen) - sum_n w_n h(q_cn)``; that last term is
    ``h(P(z_c = 1)) - I(X; z_c)`` of the single view
    (:func:`detection_information`, the same blocked
    products), which with no chosen view leaves exactly its information."""
    _, p_detect, p_outcome, _ = _split(weights, visibility, chosen, detect_prob,
                                       false_alarm_prob)
    p_miss = np.maximum(p_outcome[..., None] - p_detect, 0.0)
    joint_h = -(_xlogx(p_detect) + _xlogx(p_miss)).sum(axis=1)  # (F, C)
    chosen_h = -_xlogx(p_outcome).sum(axis=1)  # (F,)
    single = detection_information(weights, visibility, detect_prob, false_alarm_prob).T
    noise_h = binary_entropy(p_detect.sum(axis=1)) - single  # (F, C)
    return np.maximum(joint_h - chosen_h[:, None] - noise_h, 0.0).T  # >= 0: clip rounding


def joint_variance_gain(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
                        detect_prob: float, false_alarm_prob: float,
                        cells_xy_m: np.ndarray) -> np.ndarray:
    """(C, F) m^2: the expected reduction of each filter's posterior variance by the
    outcomes of the chosen views (m, N) and candidate c (visibility (C, N)), minus that by
    the chosen views alone. By the law of total variance a set of outcomes o reduces it
    by ``sum_o |S_o - P_o mu|^2 / P_o`` (``P_o``: the outcome's probability, ``S_o``: its
    mass-weighted cell positions); with no chosen view this is
    :func:`expected_variance_reduction`."""
    masses, p_detect, p_outcome, q = _split(weights, visibility, chosen, detect_prob,
                                            false_alarm_prob)
    f, m, n = masses.shape
    mean_xy = weights @ cells_xy_m  # (F, 2)
    s_outcome = masses @ cells_xy_m  # (F, M, 2)
    s_detect = np.stack([(q @ (masses * cells_xy_m[:, d]).reshape(f * m, n).T).T.reshape(
        f, m, len(q)) for d in range(2)], axis=-1)
    before = _spread_of_means(s_outcome, p_outcome, mean_xy[:, None]).sum(axis=1)  # (F,)
    after = (_spread_of_means(s_detect, p_detect, mean_xy[:, None, None])
             + _spread_of_means(s_outcome[:, :, None] - s_detect,
                                p_outcome[..., None] - p_detect, mean_xy[:, None, None]))
    return np.maximum(after.sum(axis=1) - before[:, None], 0.0).T


def expected_error_reduction(weights: np.ndarray, visibility: np.ndarray,
                             detect_prob: float, false_alarm_prob: float,
                             cells_xy_m: np.ndarray,
                             chosen: np.ndarray | None = None) -> np.ndarray:
    """(C, F) m: the expected reduction of each filter's tracking error, the mean distance
    ``sum_n w_n |x_n - mu|`` between its target and its posterior mean ``mu``, by the
    outcomes of the views ``chosen`` (m, N; none by default) and candidate c (visibility
    (C, N)), minus that by the chosen views alone.

    The one-step Bayes risk of Table II's own figure: unlike the variance (m^2) it counts
    every filter's error in metres, so a filter lost across the city does not drown the
    others (docs/design.md, "Expected error reduction"). Exact over the 2^(m+1) outcomes;
    it can be slightly negative, since the posterior mean does not minimise the mean
    distance.
    """
    weights, visibility = _check(weights, visibility)
    _check_prob(detect_prob, "detect_prob")
    _check_prob(false_alarm_prob, "false_alarm_prob")
    cells_xy_m = np.asarray(cells_xy_m, dtype=np.float64)
    chosen = np.zeros((0, weights.shape[1])) if chosen is None else np.atleast_2d(chosen)
    base = outcome_masses(weights, chosen, detect_prob, false_alarm_prob)  # (F, M, N)
    before = _mean_distance(base, cells_xy_m).sum(axis=1)  # (F,)
    out = np.empty((len(visibility), len(weights)))
    for i in range(0, len(visibility), _ROWS):
        q = false_alarm_prob + (detect_prob - false_alarm_prob) * visibility[i : i + _ROWS]
        split = base[:, :, None, None, :] * np.stack([q, 1.0 - q], axis=1)  # (F, M, R, 2, N)
        out[i : i + _ROWS] = (before[:, None]
                              - _mean_distance(split, cells_xy_m).sum(axis=(1, 3))).T
    return out


def _mean_distance(masses: np.ndarray, cells_xy_m: np.ndarray) -> np.ndarray:
    """``sum_n m_n |x_n - mean|`` of unnormalised masses (..., N) about their own mean
    (0 where they hold no mass)."""
    total = masses.sum(axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_xy = np.where(total > 1e-300, (masses @ cells_xy_m) / total, 0.0)  # (..., 2)
    dx = cells_xy_m[:, 0] - mean_xy[..., :1]
    dy = cells_xy_m[:, 1] - mean_xy[..., 1:]
    return (masses * np.sqrt(dx * dx + dy * dy)).sum(axis=-1)


def _spread_of_means(s: np.ndarray, p: np.ndarray, mean_xy: np.ndarray) -> np.ndarray:
    """``|S - P mu|^2 / P`` per outcome (0 where the outcome has no probability)."""
    squared = ((s - p[..., None] * mean_xy) ** 2).sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 1e-12, squared / p, 0.0)


def _xlogx(p: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0.0, p * np.log(np.where(p > 0.0, p, 1.0)), 0.0)


@dataclass(frozen=True)
class Objective:
    """How candidates are scored: per-filter detection terms (C, F), whether the
    belief's scene information is added, and the choice rule used by default.

    Several scouts (sequential greedy, :meth:`ScoutPlanner.plan_joint`): scout j scores
    its candidates by :meth:`gain`, what a candidate view adds to the views ``chosen`` by
    the scouts before it. The gain is the marginal value ``f(chosen + c) - f(chosen)`` of
    the objective ``f`` of the joint observation:

    * ``mi`` and ``var`` (:meth:`joint_gain` overridden) use the exact joint observation,
      every scout's own detect / no-detect outcome (independent given the target's cell):
      :func:`joint_information_gain` and :func:`joint_variance_gain` sum over the 2^m
      outcomes of the m chosen views, cheap for the few scouts of a run (K = 3: 4 rows).
      The information of such observations is monotone submodular in the set of views, so
      the greedy choice is within 1 - 1/e of the best joint choice (Nemhauser, Wolsey and
      Fisher, 1978) at K times one scout's scoring instead of W^K joint candidates; the
      variance reduction has no such guarantee, the greedy order is a heuristic there.
      Not the union of the views ("detected by some scout"): that outcome tells less than
      each scout's own, and its gain can be negative (:func:`joint_information_gain`).
    * every other objective (the default :meth:`joint_gain`) scores the noisy-or union of
      the views, ``f(union(chosen + c)) - f(union(chosen))``: for ``map`` the expected
      detections by some scout, a coverage, itself monotone submodular; for the reference
      scores an approximation (they model no outcome of their own to join).
    """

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

    def gain(self, weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
             detect_prob: float, false_alarm_prob: float, rng: np.random.Generator,
             cells_xy_m: np.ndarray | None = None) -> np.ndarray:
        """(C, F) what each candidate view (visibility (C, N)) adds to the views ``chosen``
        (m, N) of earlier scouts: :meth:`detection_terms` itself when there are none."""
        chosen = np.asarray(chosen, dtype=np.float64).reshape(-1, np.shape(visibility)[-1])
        if not len(chosen):
            return self.detection_terms(weights, visibility, detect_prob, false_alarm_prob,
                                        rng, cells_xy_m=cells_xy_m)
        return self.joint_gain(weights, visibility, chosen, detect_prob, false_alarm_prob,
                               rng, cells_xy_m=cells_xy_m)

    def joint_gain(self, weights, visibility, chosen, detect_prob, false_alarm_prob, rng,
                   cells_xy_m=None) -> np.ndarray:
        """(C, F) the objective of the noisy-or union of ``chosen`` (m >= 1, N) and each
        candidate minus that of the union of ``chosen`` alone."""
        missed = np.prod(1.0 - chosen, axis=0)[None]
        args = (detect_prob, false_alarm_prob, rng)
        union = 1.0 - (1.0 - visibility) * missed
        return (self.detection_terms(weights, union, *args, cells_xy_m=cells_xy_m)
                - self.detection_terms(weights, 1.0 - missed, *args, cells_xy_m=cells_xy_m))


class MutualInformation(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return detection_information(weights, visibility, detect_prob, false_alarm_prob)

    def joint_gain(self, weights, visibility, chosen, detect_prob, false_alarm_prob, rng,
                   cells_xy_m=None):
        return joint_information_gain(weights, visibility, chosen, detect_prob,
                                      false_alarm_prob)


class ExpectedDetections(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return expected_detections(weights, visibility, detect_prob)


class VarianceReduction(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return expected_variance_reduction(weights, visibility, detect_prob,
                                           false_alarm_prob, _centres(cells_xy_m))

    def joint_gain(self, weights, visibility, chosen, detect_prob, false_alarm_prob, rng,
                   cells_xy_m=None):
        return joint_variance_gain(weights, visibility, chosen, detect_prob,
                                   false_alarm_prob, _centres(cells_xy_m))


class ErrorReduction(Objective):
    def detection_terms(self, weights, visibility, detect_prob, false_alarm_prob, rng,
                        cells_xy_m=None):
        return expected_error_reduction(weights, visibility, detect_prob, false_alarm_prob,
                                        _centres(cells_xy_m))

    def joint_gain(self, weights, visibility, chosen, detect_prob, false_alarm_prob, rng,
                   cells_xy_m=None):
        return expected_error_reduction(weights, visibility, detect_prob, false_alarm_prob,
                                        _centres(cells_xy_m), chosen=chosen)


def _centres(cells_xy_m: np.ndarray | None) -> np.ndarray:
    if cells_xy_m is None:
        raise ValueError("the var and err objectives need the cell centres (cells_xy_m)")
    return cells_xy_m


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
        MutualInformation("mi", "argmax", scene_terms=True),
        ExpectedDetections("map", "argmax", scene_terms=False),
        VarianceReduction("var", "argmax", scene_terms=False),
        ErrorReduction("err", "argmax", scene_terms=False),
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
