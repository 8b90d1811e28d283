"""The NeRF scout: the NeRF ensemble as the scene belief of an episode."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pandas as pd
import pytest
import torch

from activescout.belief.nerf import NerfBelief
from activescout.camera import Intrinsics
from activescout.episode.runner import run_episode
from activescout.errors import UserError
from activescout.maps.synthetic import box_city
from activescout.nerf import NerfEnsemble, city_scene_box, get_profile
from activescout.recording.mcap_log import read_log

BOXES = [
    (-30.0, -20.0, 0.0, 20.0, 40.0),
    (20.0, -40.0, 50.0, -10.0, 25.0),
    (10.0, 20.0, 40.0, 50.0, 60.0),
]


@pytest.fixture(scope="module")
def trained_belief():
    """A NeRF belief trained on views of a box city from its west and south-west; its
    north-east quarter is never looked at."""
    from activescout.sim import World

    torch.set_num_threads(1)
    city = box_city(BOXES, extent_m=100.0, cells=20, altitude_cap_m=80.0)
    world = World(city, Intrinsics(64, 64))
    nerf = NerfEnsemble(city_scene_box(city), get_profile("tiny"), seed=3, map_name="boxes")
    poses = [
        np.array([-75.0, y, 60.0, yaw, -35.0])
        for y, yaw in [(-60, 40), (-30, 20), (0, 0), (30, -20), (60, -40), (-45, 10), (15, 5)]
    ]
    poses += [np.array([-20.0, -80.0, 60.0, 45.0, -40.0])]
    for pose in poses:
        nerf.observe(*world.render(pose), pose)
    belief = NerfBelief(
        nerf, city.scene, city.grid, steps_per_phase=300, scoring_intrinsics=Intrinsics(12, 12)
    )
    belief.update()
    return city, world, belief


def test_visibility_through_the_nerf_agrees_with_ground_truth(trained_belief):
    city, world, belief = trained_belief
    pose = np.array([-75.0, 0.0, 60.0, 0.0, -35.0])  # a view the NeRF was trained on
    truth = world.visible_cells_turn(pose[None], n_yaws=4)[0]
    nerf = belief.visible_cells_turn(pose[None])[0] > 0.5
    xy = city.grid.centres_m
    trained_side = (xy[:, 0] > -70.0) & (xy[:, 0] < 10.0)  # in front of the cameras
    agreement = (truth == nerf)[trained_side].mean()
    assert agreement > 0.8, agreement


def test_scene_information_larger_facing_unseen_space(trained_belief):
    _, _, belief = trained_belief
    seen = np.array([-75.0, 0.0, 60.0, 0.0, -35.0])  # trained view, facing the boxes
    unseen = np.array([70.0, 0.0, 60.0, 180.0, -35.0])  # from the east: faces never seen
    terms = belief.scene_information(np.stack([seen, unseen]))
    total = sum(terms.values())
    assert total[1] > total[0], terms


def test_free_space_follows_the_nerf(trained_belief):
    _, _, belief = trained_belief
    on_seen_wall = np.array([[-30.0, 0.0, 20.0]])  # west face of box 0, faced by the cameras
    open_air_seen = np.array([[-60.0, 0.0, 50.0]])
    assert not belief.is_free(on_seen_wall)[0]
    assert belief.is_free(open_air_seen)[0]
    assert not belief.segment_free(open_air_seen, np.array([[0.0, 0.0, 20.0]]))[0]


@pytest.fixture
def nerf_config(tiny_config):
    return tiny_config.override(
        policy="nerf-mi",
        nerf_profile="tiny",
        nerf_steps=30,
        scoring_px=6,
        nerf_render_px=16,
        planning_steps=2,
    )


def test_tiny_nerf_episode_records_the_nerf(tmp_path, small_city, nerf_config):
    torch.set_num_threads(1)
    summary = run_episode(nerf_config, tmp_path / "run", city=small_city)
    assert summary["status"] == "complete"
    messages, complete = read_log(tmp_path / "run" / "episode.mcap")
    counts = Counter(t for t, *_ in messages)
    assert complete
    for topic in ("/nerf/rgb", "/nerf/depth", "/nerf/occupied"):
        assert counts[topic] == nerf_config.planning_steps, topic
    planning = pd.read_csv(tmp_path / "run" / "planning.csv")
    assert (planning[["scene_rgb", "scene_depth", "scene_occ"]].to_numpy() >= 0).all()
    assert planning["scene_depth"].abs().sum() > 0
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    psnr = metrics["belief_psnr_db"].dropna()
    assert len(psnr) == nerf_config.planning_steps and (psnr > 10).all()
    assert (tmp_path / "run" / "nerf.pt").exists()
    config = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert config["nerf_steps"] == 30


def test_cuda_without_gpu_fails_cleanly(tmp_path, small_city, nerf_config):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(UserError, match="cuda"):
        run_episode(nerf_config.override(device="cuda"), tmp_path / "run", city=small_city)
    assert not (tmp_path / "run").exists()


def test_unknown_nerf_profile_is_refused(tmp_path, small_city, nerf_config):
    with pytest.raises(UserError, match="profile"):
        run_episode(nerf_config.override(nerf_profile="huge"), tmp_path / "run", city=small_city)
    assert not (tmp_path / "run").exists()
