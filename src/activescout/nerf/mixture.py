"""The ensemble as a predictive distribution (docs/design.md, "Ensemble mixture").

Member k predicts, per pixel, a mean ``mu_k`` and a variance ``s2_k``. The ensemble
predictive is taken as Gaussian with the mixture moments: mean ``mean_k mu_k`` and
variance ``S2 = mean_k s2_k + var_k mu_k`` (law of total variance: the second term is
the members' disagreement, the epistemic part). The information measures built on these
moments live in :mod:`activescout.belief.information`, with the scene belief that uses
them.
"""

from __future__ import annotations

import numpy as np


def mixture_moments(mu_k: np.ndarray, s2_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Members on axis 0: ``(mean, S2)`` with ``S2 = mean_k s2_k + var_k mu_k``."""
    return mu_k.mean(0), s2_k.mean(0) + mu_k.var(0)


def add_mixture(out: dict[str, np.ndarray], member_axis: int = 0) -> dict[str, np.ndarray]:
    """Add ``rgb_mean, rgb_mix_var, depth_mean, depth_mix_var, opacity_mean`` to a render
    dict whose per-member arrays have the members on ``member_axis``."""
    def moments(mu, s2):
        mu, s2 = np.moveaxis(mu, member_axis, 0), np.moveaxis(s2, member_axis, 0)
        return mixture_moments(mu, s2)

    out["rgb_mean"], out["rgb_mix_var"] = moments(out["rgb"], out["rgb_var"])
    out["depth_mean"], out["depth_mix_var"] = moments(out["depth"], out["depth_var"])
    out["opacity_mean"] = out["opacity"].mean(member_axis)
    return out
