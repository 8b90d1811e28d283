"""Shared fixtures: a small synthetic city, tiny episode settings, the CLI in-process."""

import sys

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


# Four walls, 20 m thick, around a 60 m courtyard off the boxes: free cells no walker
# reaches (CityMap.walkable leaves them out).
COURTYARD_WALLS = [
    (80, 80, 180, 100, 30),
    (80, 160, 180, 180, 30),
    (80, 100, 100, 160, 30),
    (160, 100, 180, 160, 30),
]


@pytest.fixture(scope="session")
def small_city():
    return box_city(BOXES)


@pytest.fixture(scope="session")
def courtyard_city():
    """The small city with a sealed courtyard: 6 x 6 free cells off the walkable ones."""
    return box_city(BOXES + COURTYARD_WALLS)


# An episode of 30 control steps at 64 px: seconds, with every part exercised. Tests that
# need a different episode override fields of this one (tiny_episode(planning_steps=2)).
TINY_EPISODE = dict(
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


# shorter still, for tests that need several runs (reports, sweeps), not long ones
SHORT_EPISODE = dict(planning_steps=2, control_steps=5, survey_images=4, candidates=3,
                     particles=2, turn_steps=2)


def tiny_episode(**overrides) -> EpisodeConfig:
    return EpisodeConfig(**{**TINY_EPISODE, **overrides})


@pytest.fixture
def tiny_config():
    return tiny_episode()


@pytest.fixture
def cli(monkeypatch, capsys):
    """``cli(*args)`` runs ``activescout ARGS`` in this process, through the same entry point
    as the installed command, and returns (exit code, stderr lines)."""

    def run(*args) -> tuple[int, list[str]]:
        from activescout.cli.main import main

        monkeypatch.setattr(sys, "argv", ["activescout", *map(str, args)])
        with pytest.raises(SystemExit) as info:
            main()
        return info.value.code, capsys.readouterr().err.strip().splitlines()

    return run
