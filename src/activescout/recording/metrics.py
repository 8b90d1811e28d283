"""Tracking error: the paper's figure of merit (docs/design.md, "Tracking error")."""

from __future__ import annotations

import numpy as np


def tracking_errors_m(true_xy_m: np.ndarray, estimate_xy_m: np.ndarray) -> np.ndarray:
    """Per-target planar error |true xy - estimated xy|, shapes (..., m, 2) -> (..., m)."""
    return np.linalg.norm(np.asarray(true_xy_m) - np.asarray(estimate_xy_m), axis=-1)


def tracking_error_summary(errors_m: np.ndarray) -> dict[str, float]:
    """TE mean / min / max of one run from its (T steps, m targets) error table: for each
    target the mean, min and max over time, then the mean over targets."""
    errors_m = np.asarray(errors_m, dtype=np.float64)
    if errors_m.ndim != 2 or errors_m.size == 0:
        raise ValueError(f"need a (steps, targets) error table, got shape {errors_m.shape}")
    return {
        "te_mean_m": float(errors_m.mean(axis=0).mean()),
        "te_min_m": float(errors_m.min(axis=0).mean()),
        "te_max_m": float(errors_m.max(axis=0).mean()),
    }


def all_found_step(errors_m: np.ndarray, threshold_m: float = 20.0) -> int | None:
    """The paper's exploration figure: the first control step from which every target's
    error stays below ``threshold_m`` to the end of the run; None if never."""
    errors_m = np.asarray(errors_m, dtype=np.float64)
    below = np.all(errors_m < threshold_m, axis=1)
    if errors_m.size == 0 or not below[-1]:
        return None
    broken = np.flatnonzero(~below)
    return int(broken[-1] + 1) if len(broken) else 0
