"""Training losses: l1 colour, l1 depth (unit-free), opacity towards the observed sky."""

from __future__ import annotations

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
