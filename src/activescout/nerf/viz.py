"""Pictures of what the NeRF knows: real | NeRF RGB | NeRF depth, side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def depth_colours(depth_m: np.ndarray, max_m: float) -> np.ndarray:
    """uint8 (H, W, 3): near is bright, far is dark, sky (0) black."""
    from matplotlib import colormaps

    scaled = np.clip(depth_m / max(max_m, 1e-6), 0, 1)
    rgb = colormaps["magma_r"](scaled)[..., :3]
    rgb[depth_m <= 0] = 0.0
    return (rgb * 255).astype(np.uint8)


def side_by_side(rgb_true: np.ndarray, depth_true_m: np.ndarray, rgb_pred: np.ndarray,
                 depth_pred_m: np.ndarray, path: Path) -> Path:
    """Write one PNG: true RGB | NeRF RGB | NeRF depth | true depth."""
    max_m = float(np.percentile(depth_true_m[depth_true_m > 0], 98)) if np.any(
        depth_true_m > 0) else 1.0
    pred = (np.clip(rgb_pred, 0, 1) * 255).astype(np.uint8)
    panels = [rgb_true, pred, depth_colours(depth_pred_m, max_m),
              depth_colours(depth_true_m, max_m)]
    Image.fromarray(np.concatenate(panels, axis=1)).save(path)
    return Path(path)
