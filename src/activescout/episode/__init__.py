"""The episode: the paper's experiment loop, its config and its recording."""

from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode

__all__ = ["EpisodeConfig", "run_episode"]
