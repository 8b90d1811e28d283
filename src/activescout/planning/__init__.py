"""Planning: the scout planner and its parts (candidates, objectives, choice, trajectories)."""

from activescout.planning.candidates import FreeSpace, sample_candidates
from activescout.planning.choose import choice_probabilities, choose
from activescout.planning.objectives import (
    OBJECTIVES,
    Objective,
    binary_entropy,
    detection_information,
    expected_detections,
    expected_error_reduction,
    expected_variance_reduction,
)
from activescout.planning.trajectory import Trajectory, free_path, plan_trajectory, segments_free

__all__ = [
    "OBJECTIVES",
    "FreeSpace",
    "Objective",
    "Trajectory",
    "binary_entropy",
    "choice_probabilities",
    "choose",
    "detection_information",
    "expected_detections",
    "expected_error_reduction",
    "expected_variance_reduction",
    "free_path",
    "plan_trajectory",
    "sample_candidates",
    "segments_free",
]
