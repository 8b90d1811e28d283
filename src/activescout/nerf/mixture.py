"""The ensemble as a predictive distribution (DESIGN.md "Information measures").

Member k predicts, per pixel, a mean ``mu_k`` and a variance ``s2_k``. The ensemble
predictive is taken as Gaussian with the mixture moments: mean ``mean_k mu_k`` and
variance ``S2 = mean_k s2_k + var_k mu_k`` (law of total variance: the second term is
the members' disagreement, the epistemic part). Variances are clamped below by a floor
so that a member that is certain (s2 -> 0) gives a finite log.
"""

from __future__ import annotations

import numpy as np

#: Default variance floors: colour in [0, 1] units^2, depth in m^2.
RGB_VAR_FLOOR = 1e-4
DEPTH_VAR_FLOOR_M2 = 1e-2


def mixture_moments(mu_k: np.ndarray, s2_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Members on axis 0: ``(mean, S2)`` with ``S2 = mean_k s2_k + var_k mu_k``."""
    return mu_k.mean(0), s2_k.mean(0) + mu_k.var(0)


def gaussian_information(mu_k: np.ndarray, s2_k: np.ndarray, floor: float) -> float:
    """``mean over pixels of 0.5 log S2 - mean_k 0.5 log s2_k`` (members on axis 0)."""
    _, s2_mix = mixture_moments(mu_k, s2_k)
    s2_mix = np.maximum(s2_mix, floor)
    s2_k = np.maximum(s2_k, floor)
    return float(np.mean(0.5 * np.log(s2_mix) - np.mean(0.5 * np.log(s2_k), axis=0)))


def binary_entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return -(p * np.log(p) + (1 - p) * np.log(1 - p))


def occupancy_information(opacity_k: np.ndarray) -> float:
    """``h(mean_k a_k) - mean_k h(a_k)`` averaged over pixels (members on axis 0)."""
    return float(np.mean(binary_entropy(opacity_k.mean(0)) -
                         binary_entropy(opacity_k).mean(0)))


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
