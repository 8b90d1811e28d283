"""Scene predictive information from an ensemble's renders (docs/design.md, "Scene information").

Each member k renders, per pixel, a mean ``mu_k`` and a variance ``s2_k`` (the variance
of the volume-rendering integral) for colour and for depth, and an accumulated opacity
``a_k``. The ensemble predictive is modelled as a Gaussian with the mixture variance

    S2 = mean_k(s2_k) + var_k(mu_k)        (law of total variance),

which keeps the members' disagreement (the epistemic part), so the information a view
would bring about the scene is

    I = mean over pixels of [ 0.5 log S2 - mean_k 0.5 log s2_k ]   (nats, >= 0),

and for occupancy (does the ray hit anything) the exact Bernoulli mixture term

    I_occ = mean over pixels of [ h(mean_k a_k) - mean_k h(a_k) ].
"""

from __future__ import annotations

import numpy as np

from activescout.planning.objectives import binary_entropy

#: Floors on the per-pixel variances: a perfectly confident member would otherwise make
#: log s2 -> -inf. Colour in [0, 1] units squared; depth in metres squared.
RGB_VAR_FLOOR = 1e-4
DEPTH_VAR_FLOOR_M2 = 1.0


def gaussian_mixture_information(mean: np.ndarray, var: np.ndarray, floor: float) -> np.ndarray:
    """Information per view from member means and variances of shape (K, P, ...pixels).

    Returns (P,): the pixel (and channel) average of 0.5 log S2 - mean_k 0.5 log s2_k.
    """
    var = np.maximum(np.asarray(var, dtype=np.float64), floor)
    mixture = var.mean(axis=0) + np.asarray(mean, dtype=np.float64).var(axis=0)
    per_pixel = 0.5 * np.log(mixture) - 0.5 * np.log(var).mean(axis=0)
    return per_pixel.reshape(per_pixel.shape[0], -1).mean(axis=1)


def occupancy_information(opacity: np.ndarray) -> np.ndarray:
    """(K, P, ...pixels) accumulated opacities -> (P,) Bernoulli mixture information."""
    opacity = np.clip(np.asarray(opacity, dtype=np.float64), 0.0, 1.0)
    per_pixel = binary_entropy(opacity.mean(axis=0)) - binary_entropy(opacity).mean(axis=0)
    return per_pixel.reshape(per_pixel.shape[0], -1).mean(axis=1)


def scene_information_terms(renders: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The three scene terms from batched member renders.

    ``renders`` holds ``rgb`` (K, P, H, W, 3) in [0, 1], ``rgb_var`` (same shape or
    (K, P, H, W)), ``depth`` and ``depth_var`` (K, P, H, W) in metres, ``opacity``
    (K, P, H, W). Returns ``{"rgb", "depth", "occ"}`` -> (P,) in nats.
    """
    rgb_var = renders["rgb_var"]
    if rgb_var.ndim == renders["rgb"].ndim - 1:
        rgb_var = rgb_var[..., None]
    return {
        "rgb": gaussian_mixture_information(renders["rgb"], rgb_var, RGB_VAR_FLOOR),
        "depth": gaussian_mixture_information(
            renders["depth"], renders["depth_var"], DEPTH_VAR_FLOOR_M2
        ),
        "occ": occupancy_information(renders["opacity"]),
    }
