"""Shared fixtures: a small synthetic city and tiny episode settings."""

import pytest

from activescout.episode.config import EpisodeConfig
from activescout.maps.synthetic import box_city

# Four boxes of different heights around the origin: enough to occlude.
BOXES = [
    (-60, -60, -20, -20, 60),
    (20, 20, 80, 50, 40),
    (-50, 30, -10, 90, 80),
    (40, -80, 90, -30, 30),
]


@pytest.fixture(scope="session")
def small_city():
    return box_city(BOXES)


@pytest.fixture
def tiny_config():
    """An episode of 30 control steps at 64 px: seconds, with every part exercised."""
    return EpisodeConfig(
        map="boxes",
        policy="gt-mi",
        planning_steps=3,
        control_steps=8,
        survey_images=6,
        candidates=4,
        particles=3,
        width_px=64,
        height_px=64,
        visibility_px=32,
        turn_steps=3,
    )
