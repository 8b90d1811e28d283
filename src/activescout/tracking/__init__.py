"""Tracking: grid Bayes filters over the filter grid, one per found target plus a spare."""

from activescout.tracking.filter import (
    DEFAULT_ESTIMATOR,
    DEFAULT_MOTION_RULE,
    ESTIMATORS,
    FILTER_CELLS,
    MOTION_RULES,
    NEGATIVE_UPDATES,
    GridBayesFilter,
)
from activescout.tracking.kernels import (
    DEFAULT_KERNEL,
    KERNELS,
    corner_ring_kernel,
    gaussian_kernel,
    make_kernel,
)
from activescout.tracking.tracker import SPARE_PRIORS, MultiTargetTracker

__all__ = [
    "DEFAULT_ESTIMATOR",
    "DEFAULT_MOTION_RULE",
    "ESTIMATORS",
    "FILTER_CELLS",
    "MOTION_RULES",
    "NEGATIVE_UPDATES",
    "SPARE_PRIORS",
    "DEFAULT_KERNEL",
    "KERNELS",
    "GridBayesFilter",
    "MultiTargetTracker",
    "corner_ring_kernel",
    "gaussian_kernel",
    "make_kernel",
]
