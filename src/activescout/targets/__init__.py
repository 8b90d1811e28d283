"""Targets: policies that move ground targets one graph edge per control step."""

from activescout.targets.policies import (
    TARGET_POLICIES,
    ActiveHiding,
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
    "GoalSeeking",
    "RandomWalk",
    "SeenBuffer",
    "Stationary",
    "TargetPolicy",
    "make_target_policy",
]
