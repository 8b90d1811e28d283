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
from activescout.recording.topics import NERF_DEPTH, NERF_OCCUPIED, NERF_RGB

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


@pytest.mark.slow
def test_visibility_through_the_nerf_agrees_with_ground_truth(trained_belief):
    city, world, belief = trained_belief
    pose = np.array([-75.0, 0.0, 60.0, 0.0, -35.0])  # a view the NeRF was trained on
    truth = world.visible_cells_turn(pose[None], n_yaws=4)[0]
    nerf = belief.visible_cells_turn(pose[None])[0] > 0.5
    xy = city.grid.centres_m
    trained_side = (xy[:, 0] > -70.0) & (xy[:, 0] < 10.0)  # in front of the cameras
    agreement = (truth == nerf)[trained_side].mean()
    assert agreement > 0.8, agreement


@pytest.mark.slow
def test_scene_information_larger_facing_unseen_space(trained_belief):
    _, _, belief = trained_belief
    seen = np.array([-75.0, 0.0, 60.0, 0.0, -35.0])  # trained view, facing the boxes
    unseen = np.array([70.0, 0.0, 60.0, 180.0, -35.0])  # from the east: faces never seen
    terms = belief.scene_information(np.stack([seen, unseen]))
    total = sum(terms.values())
    assert total[1] > total[0], terms


@pytest.mark.slow
def test_free_space_follows_the_nerf(trained_belief):
    _, _, belief = trained_belief
    on_seen_wall = np.array([[-30.0, 0.0, 20.0]])  # west face of box 0, faced by the cameras
    open_air_seen = np.array([[-60.0, 0.0, 50.0]])
    assert not belief.is_free(on_seen_wall)[0]
    assert belief.is_free(open_air_seen)[0]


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


@pytest.mark.slow
def test_tiny_nerf_episode_records_the_nerf(tmp_path, small_city, nerf_config):
    torch.set_num_threads(1)
    summary = run_episode(nerf_config, tmp_path / "run", city=small_city)
    assert summary["status"] == "complete"
    messages, complete = read_log(tmp_path / "run" / "episode.mcap")
    counts = Counter(t for t, *_ in messages)
    assert complete
    for topic in (NERF_RGB, NERF_DEPTH, NERF_OCCUPIED):
        assert counts[topic] == nerf_config.planning_steps, topic
    planning = pd.read_csv(tmp_path / "run" / "planning.csv")
    assert (planning[["scene_rgb", "scene_depth", "scene_occ"]].to_numpy() >= 0).all()
    assert planning["scene_depth"].abs().sum() > 0
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    psnr = metrics["belief_psnr_db"].dropna()
    assert len(psnr) == nerf_config.planning_steps and (psnr > 10).all()
    assert (tmp_path / "run" / "nerf.pt").exists()
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert recorded["config"]["nerf_steps"] == 30
    assert recorded["nerf"]["name"] == nerf_config.nerf_profile  # the profile as trained
    # the precision it trained in (auto resolved), why, and the CPU
    machine = recorded["machine"]
    assert recorded["config"]["precision"] == machine["precision"] in ("fp32", "bf16")
    assert recorded["nerf"]["trainer"]["bf16"] == (machine["precision"] == "bf16")
    assert machine["setting"] == "auto" and machine["cpu"]["model"]
    from activescout.sweep import is_complete
    from activescout.sweep.grid import make_run

    assert is_complete(tmp_path / "run", make_run(nerf_config).config_hash)  # a sweep skips it
    # the report draws the paper's Figure 7 for NeRF runs
    from PIL import Image

    from activescout.report.build import write_report

    report = write_report([tmp_path / "run"], tmp_path / "report", city_loader=lambda _: small_city)
    assert report.per_run["psnr_mean_db"].tolist() == pytest.approx([psnr.mean()])
    for png in ("psnr.png", "runs/run/psnr.png"):
        assert (tmp_path / "report" / png) in report.files
        assert Image.open(tmp_path / "report" / png).size[0] > 300


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_a_nerf_episode_is_the_same_on_one_thread_and_two(tmp_path, small_city, nerf_config,
                                                          precision):
    """Same seed and config, the same run on one thread and on two (the occupancy refresh
    once depended on the order its threads wrote a cell drawn twice; on two threads the
    members train side by side, one thread each, so oneDNN's bf16 weight gradient, whose
    rounding follows its thread count, runs on one thread either way)."""
    before = torch.get_num_threads()
    tables = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            run = tmp_path / f"threads{threads}"
            run_episode(nerf_config.override(planning_steps=1, precision=precision), run,
                        city=small_city)
            # every column but the timings
            tables.append([pd.read_csv(run / name).filter(regex=r"^(?!time_|belief_.*_s$)")
                           for name in ("metrics.csv", "planning.csv")])
    finally:
        torch.set_num_threads(before)
    for one, two in zip(*tables, strict=True):
        pd.testing.assert_frame_equal(one, two, check_exact=True)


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


@pytest.mark.slow
def test_offline_variant_starts_from_the_pretraining_flights_nerf(tmp_path, small_city,
                                                                  nerf_config):
    from activescout.report.runs import find_runs, method_label

    torch.set_num_threads(1)
    config = nerf_config.override(pretrain_steps=1, pretrain_nerf_steps=20, planning_steps=1)
    seen_steps = []
    summary = run_episode(config, tmp_path / "run", city=small_city,
                          progress=lambda step, total, te: seen_steps.append((step, total)))
    assert summary["status"] == "complete"
    run = tmp_path / "run"
    pre = config.pretrain_config
    assert pre.seed != config.seed and pre.planning_steps == 1
    pre_metrics = pd.read_csv(run / "pretrain_metrics.csv")
    assert len(pre_metrics) == pre.total_steps
    assert (run / "pretrain_nerf.pt").exists() and (run / "pretrain_episode.mcap").exists()
    metrics = pd.read_csv(run / "metrics.csv")
    assert len(metrics) == config.total_steps
    # the episode's NeRF holds the pretraining images before its own
    first_images = metrics["belief_images"].dropna().iloc[0]
    assert first_images == pre.total_steps + config.survey_images
    # one progress bar over both flights
    grand = pre.total_steps + config.total_steps
    assert seen_steps[-1] == (grand, grand) and all(t == grand for _, t in seen_steps)
    assert find_runs([tmp_path]) == [run.resolve()]  # the pretraining is not a run
    saved = json.loads((run / "config.json").read_text())["config"]
    assert saved["pretrain_nerf_steps"] == 20 and method_label(saved) == "nerf-mi:offline (tiny)"


def test_pretraining_needs_a_nerf_policy(tiny_config):
    with pytest.raises(UserError, match="pretrain"):
        tiny_config.override(policy="gt-mi", pretrain_steps=2)


@pytest.mark.slow
def test_sampled_psnr_estimates_the_whole_image_psnr(trained_belief):
    _, _, belief = trained_belief
    whole = belief.nerf.psnr(4)
    sampled = belief.nerf.psnr(4, pixels=1024)
    assert abs(sampled - whole) < 1.0, (sampled, whole)
    assert belief.nerf.psnr(4, pixels=1024) == sampled  # the same pixels each time


@pytest.mark.slow
def test_strided_seen_marking_covers_what_every_pixel_marks():
    """Every 4th ray per axis at 320 px, from a random offset per image, then the one-cell
    closure: on a survey's overlapping views (a yaw turn, as every episode starts),
    nearly all the free space that marching every pixel's ray finds."""
    import dataclasses

    from activescout.sim import World

    city = box_city(BOXES, extent_m=100.0, cells=20, altitude_cap_m=80.0)
    world = World(city, Intrinsics(320, 320))
    poses = [np.array([-20.0, -20.0, 60.0, yaw, -35.0]) for yaw in np.arange(0, 360, 15)]
    free, surface = {}, {}
    for stride, rays_px in ((1, 320), (4, 80)):
        base = get_profile("tiny")
        cfg = dataclasses.replace(
            base, sampler=dataclasses.replace(base.sampler, occ_mark_rays_px=rays_px))
        nerf = NerfEnsemble(city_scene_box(city), cfg, seed=3, map_name="boxes")
        for pose in poses:
            nerf.observe(*world.render(pose), pose)
        free[stride] = ~nerf.occupancy.fine  # seen, empty, after the closure
        surface[stride] = nerf.occupancy.surface
    assert free[1].sum() > 10_000
    covered = (free[4] & free[1]).sum() / free[1].sum()
    assert covered > 0.9, float(covered)
    assert torch.equal(surface[4], surface[1])  # every surface point is marked


@pytest.mark.slow
def test_run_folder_checkpoint_is_compact_and_renders_the_same(trained_belief, tmp_path):
    _, _, belief = trained_belief
    nerf = belief.nerf
    full = nerf.save(tmp_path / "full.pt")
    compact = nerf.save(tmp_path / "compact.pt", optimizer=False)
    assert compact.stat().st_size < 0.6 * full.stat().st_size
    back = NerfEnsemble.load(compact, map_name="boxes")
    pose = np.array([-75.0, 0.0, 60.0, 0.0, -35.0])
    a, b = nerf.render(pose), back.render(pose)
    np.testing.assert_allclose(a["rgb"], b["rgb"], atol=1e-6)
    assert torch.equal(nerf.occupancy.fine, back.occupancy.fine)


def test_nan_in_training_stops_the_run_with_its_recording_intact(tmp_path, small_city,
                                                                 nerf_config, monkeypatch):
    from activescout.nerf import NonFiniteLossError
    from activescout.nerf.trainer import Trainer

    def diverge(self, buffer, steps):
        raise NonFiniteLossError("training step 1 gave a non-finite loss")

    monkeypatch.setattr(Trainer, "train", diverge)
    config = nerf_config.override(survey_images=2)  # the run stops at the survey's end
    with pytest.raises(UserError, match="diverged"):
        run_episode(config, tmp_path / "run", city=small_city)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "failed" and "diverged" in summary["error"]
    assert summary["steps"] == config.survey_images  # the survey, then the first update
    messages, complete = read_log(tmp_path / "run" / "episode.mcap")
    assert complete and messages


@pytest.mark.slow
def test_recorded_occupancy_is_what_free_space_treats_as_solid(trained_belief):
    _, _, belief = trained_belief
    occupied = belief.snapshot(np.array([-75.0, 0.0, 60.0, 0.0, -35.0]))["occupied_m"]
    assert len(occupied) > 0
    assert not belief.is_free(occupied).any()


@pytest.mark.slow
def test_belief_psnr_is_on_the_configured_pixels_or_off(trained_belief):
    city, _, belief = trained_belief
    kept = belief.psnr_pixels, belief.steps_per_phase
    try:
        belief.steps_per_phase = 0  # the PSNR only (and an occupancy refresh)
        assert belief.psnr_pixels == 256  # the documented default
        belief.psnr_pixels = 64
        metrics = belief.update()
        assert metrics["psnr_db"] == belief.nerf.psnr(belief.psnr_views, pixels=64)
        belief.psnr_pixels = 0
        off = belief.update()
        assert np.isnan(off["psnr_db"]) and off["eval_s"] < metrics["eval_s"]
    finally:
        belief.psnr_pixels, belief.steps_per_phase = kept
