"""Planning objectives over the target filters: detection information and MAP.

Shapes: ``weights`` (F, N) posterior of F filters over N grid cells (rows sum to 1);
``visibility`` (C, N) the probability in [0, 1] that a target in each cell would be in
view of candidate C (for the planner: the union over the final yaw turn, averaged
over the candidate's pose particles). Both objectives are two matrix products, so
100 candidates x 5 filters x 8000 cells cost a few milliseconds.
"""

from __future__ import annotations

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
    ``I = h(sum_c w_c q_c) - sum_c w_c h(q_c)`` (DESIGN.md, "Information measures").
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


#: Objectives by policy: ``OBJECTIVES[name](weights, visibility, detect_prob) -> (C, F)``.
OBJECTIVES = {
    "mi": detection_information,
    "map": expected_detections,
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
