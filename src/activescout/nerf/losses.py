"""Training losses: l1 colour, l1 depth (unit-free), opacity towards the observed sky,
and density in space the cameras saw through."""

from __future__ import annotations

import math

import torch


def rgb_l1(rendered: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
    return (rendered - observed).abs().mean()


def depth_l1(rendered_m: torch.Tensor, observed_m: torch.Tensor, scale_m: float) -> torch.Tensor:
    """Mean |rendered - observed| / scale over the pixels that see a surface."""
    surface = observed_m > 0
    if not bool(surface.any()):
        return rendered_m.sum() * 0.0
    return (rendered_m[surface] - observed_m[surface]).abs().mean() / scale_m


def opacity_l1(opacity: torch.Tensor, observed_m: torch.Tensor) -> torch.Tensor:
    """Sky pixels (depth 0) push the accumulated opacity to 0, surface pixels to 1."""
    target = (observed_m > 0).to(opacity.dtype)
    return (opacity - target).abs().mean()


def free_space(sigma: torch.Tensor, threshold: float) -> torch.Tensor:
    """Mean log-density above half the occupancy threshold (1/m) at points in seen free
    space: zero once the field is empty enough there for the occupancy grid to skip it,
    and a pull of the same strength on a faint floater as on a dense one (a penalty on
    ``sigma`` itself would barely move the faint ones that rendering still adds up)."""
    if sigma.numel() == 0:
        return sigma.sum() * 0.0
    log_sigma = torch.log(sigma.clamp(min=1e-30))
    return torch.relu(log_sigma - math.log(0.5 * threshold)).mean()
