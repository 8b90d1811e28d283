"""Volume rendering of intervals: colour, depth, their variances, opacity, transmittance.

Along a ray the field gives density ``sigma_i`` (per metre) and colour ``c_i`` on
intervals of metric length ``delta_i``; the weight of interval i is
``w_i = T_i (1 - exp(-sigma_i delta_i))`` with ``T_i = exp(-sum_{j<i} sigma_j delta_j)``.
A ray either stops in interval i (probability ``w_i``) or leaves the box into the sky
(probability ``1 - opacity``), where its colour is the learned background and its depth
is :data:`activescout.camera.SKY_DEPTH_M` (0). Rendered colour and depth are the means
of that distribution and the variances (docs/design.md, "Rendered moments"; the paper's
``var(y) = int p sigma (c - y)^2``) are its variances, so a sky pixel the model is
sure of has depth 0 and variance 0.
"""

from __future__ import annotations

import torch

from activescout.camera import SKY_DEPTH_M


def weights(sigma: torch.Tensor, t_lo: torch.Tensor, t_hi: torch.Tensor,
            dir_norm: torch.Tensor) -> torch.Tensor:
    """Weights (R, S) of each interval; ``sigma`` is 0 on invalid intervals."""
    tau = sigma * (t_hi - t_lo) * dir_norm[:, None]
    before = torch.cumsum(tau, dim=1) - tau
    return torch.exp(-before) * (1.0 - torch.exp(-tau))


def composite(sigma: torch.Tensor, rgb: torch.Tensor, t_lo: torch.Tensor, t_hi: torch.Tensor,
              t_sample: torch.Tensor, dir_norm: torch.Tensor, background: torch.Tensor,
              with_variance: bool = True) -> dict[str, torch.Tensor]:
    w = weights(sigma, t_lo, t_hi, dir_norm)
    opacity = w.sum(1)
    sky = (1.0 - opacity).clamp(min=0.0)
    colour = (w[..., None] * rgb).sum(1) + sky[:, None] * background
    depth = (w * t_sample).sum(1) + sky * SKY_DEPTH_M
    out = {"rgb": colour, "depth": depth, "opacity": opacity}
    if with_variance:
        out["rgb_var"] = (w[..., None] * (rgb - colour[:, None]) ** 2).sum(1) + sky[:, None] * (
            background - colour) ** 2
        out["depth_var"] = (w * (t_sample - depth[:, None]) ** 2).sum(1) + sky * (
            SKY_DEPTH_M - depth) ** 2
    return out


def transmittance(sigma: torch.Tensor, t_lo: torch.Tensor, t_hi: torch.Tensor,
                  dir_norm: torch.Tensor) -> torch.Tensor:
    """``exp(-integral of density)`` over all intervals of each ray (R,)."""
    return torch.exp(-(sigma * (t_hi - t_lo) * dir_norm[:, None]).sum(1))
