"""Scene beliefs: the known map and (later) the online NeRF ensemble."""

from activescout.belief.base import SCENE_TERMS, SceneBelief
from activescout.belief.ground_truth import GroundTruthMap

__all__ = ["SCENE_TERMS", "GroundTruthMap", "SceneBelief"]
