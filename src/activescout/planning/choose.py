"""Choosing one candidate from its scores."""

from __future__ import annotations

import numpy as np

#: Rules over the summed scores; ``reference-softmax`` (the reference code's two-stage
#: softmax over per-filter terms, :func:`~activescout.planning.objectives.reference_choice`)
#: is applied by the planner, which has those terms.
RULES = ("proportional", "softmax", "argmax")
CHOICE_RULES = (*RULES, "reference-softmax")


def choice_probabilities(scores: np.ndarray, rule: str = "proportional",
                         temperature: float = 1.0) -> np.ndarray:
    """(W,) probability of choosing each candidate.

    * ``proportional``: p ∝ max(score, 0), the paper's multinomial sampling ("larger
      I more likely"); information is non-negative, so this needs no temperature.
    * ``softmax``: p ∝ exp(score / temperature).
    * ``argmax``: uniform over the candidates with the largest score (the greedy MAP
      baseline; ties broken at random).

    Scores that give no preference (all zero for ``proportional``) give uniform p.
    """
    scores = np.asarray(scores, dtype=np.float64).ravel()
    if scores.size == 0:
        raise ValueError("no candidates to choose from")
    if not np.isfinite(scores).all():
        raise ValueError("candidate scores contain NaN or infinity")
    if rule == "proportional":
        p = np.maximum(scores, 0.0)
    elif rule == "softmax":
        if temperature <= 0:
            raise ValueError(f"softmax temperature must be positive, got {temperature}")
        p = np.exp((scores - scores.max()) / temperature)
    elif rule == "argmax":
        p = (scores == scores.max()).astype(float)
    else:
        raise ValueError(f"unknown choice rule {rule!r}; choose one of {', '.join(RULES)}")
    total = p.sum()
    return p / total if total > 0 else np.full(scores.size, 1.0 / scores.size)


def choose(scores: np.ndarray, rng: np.random.Generator, rule: str = "proportional",
           temperature: float = 1.0) -> int:
    """Index of the chosen candidate, drawn with :func:`choice_probabilities`."""
    p = choice_probabilities(scores, rule, temperature)
    return int(rng.choice(p.size, p=p))
