"""The visibility method is a config field: checked, recorded, hashed, given to the World."""

import json

import pytest
from conftest import tiny_episode

from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode
from activescout.errors import UserError
from activescout.sim.heightfield import HeightFieldVisibility
from activescout.sweep import SweepSpec, parse_sets


def test_an_unknown_visibility_is_refused_with_the_choices():
    with pytest.raises(UserError, match="unknown visibility 'xray'.*heightfield, render"):
        EpisodeConfig(visibility="xray")
    assert parse_sets(["visibility=render"]) == {"visibility": "render"}


def test_a_render_run_records_it_and_never_walks_the_height_field(
        small_city, tmp_path, monkeypatch):
    def walked(*args, **kwargs):
        raise AssertionError("a run with visibility=render used the height field")

    monkeypatch.setattr(HeightFieldVisibility, "visible", walked)
    run_episode(tiny_episode(visibility="render", planning_steps=1), tmp_path / "run",
                city=small_city)
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert recorded["config"]["visibility"] == "render"


def test_two_runs_differing_only_in_visibility_are_two_identities():
    def run(method):
        return SweepSpec(maps=("a",), policies=("gt-mi",), seeds=(1,),
                         settings={"visibility": method}).runs()[0]

    render, heightfield = run("render"), run("heightfield")
    assert render.config_hash != heightfield.config_hash and render.name != heightfield.name
    assert heightfield.config_hash == SweepSpec(maps=("a",), policies=("gt-mi",), seeds=(1,)
                                                ).runs()[0].config_hash  # the default
