"""Targets: policies that move ground targets along the ground graph."""

from activescout.targets.policies import (
    TARGET_POLICIES,
    ActiveHiding,
    EvasiveHiding,
    GoalSeeking,
    RandomWalk,
    SeenBuffer,
    Stationary,
    TargetPolicy,
    make_target_policy,
)

__all__ = [
    "TARGET_POLICIES",
    "ActiveHiding",
    "EvasiveHiding",
    "GoalSeeking",
    "RandomWalk",
    "SeenBuffer",
    "Stationary",
    "TargetPolicy",
    "make_target_policy",
]
