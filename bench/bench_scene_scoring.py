"""One planning step through the NeRF belief: scene information of the candidates by
the resolution of the scoring renders, and the candidates' visibility of the filter
cells.

    python bench/bench_scene_scoring.py [--map philly_cc] [--steps 50] [--threads 1]

Trains the NeRF belief on the episode's 30-image survey, samples one planning step's
candidates (10 waypoints x 10 particles), and scores them at 16 px (the baseline) and
lower: seconds, the speed-up, and how well each resolution's candidate scores agree
with the baseline's (largest relative difference, same best candidate). Visibility:
occlusion lines from every snapped origin to every cell (the baseline) against only the
lines to cells some pose of that origin sees within range (what the belief does).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from activescout.belief.nerf import nerf_belief_for
from activescout.camera import Intrinsics
from activescout.episode.config import EpisodeConfig
from activescout.episode.survey import free_position_near, survey_poses
from activescout.maps import load_city
from activescout.planning.candidates import sample_candidates
from activescout.sim import World


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--steps", type=int, default=50, help="training steps after the survey")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--resolutions", default="16,12,8,6")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    city = load_city(args.map)
    config = EpisodeConfig(map=args.map, policy="nerf-mi")
    belief = nerf_belief_for(config, city)
    world = World(city, Intrinsics(config.width_px, config.height_px, config.hfov_deg))
    rng = np.random.default_rng(0)
    start = free_position_near(
        city, np.array([*city.scene.start_m[:2], city.scene.survey_altitude_m])
    )
    for pose in survey_poses(start, city.scene, config.survey_images, rng):
        belief.observe(*world.render(pose), pose)
    belief.nerf.train(args.steps)
    scene = city.scene
    poses = sample_candidates(
        rng, belief, bounds_xy_m=(scene.grid_x_m, scene.grid_y_m),
        altitude_range_m=scene.waypoint_altitude_m, n_waypoints=10, n_particles=10,
    ).reshape(-1, 5)
    belief.nerf.occupancy.refresh()  # not part of scoring
    results = {}
    for px in map(int, args.resolutions.split(",")):
        belief.scoring_intrinsics = Intrinsics(px, px, config.hfov_deg)
        t0 = time.perf_counter()
        terms = belief.scene_information(poses)
        seconds = time.perf_counter() - t0
        results[px] = (seconds, sum(terms.values()).reshape(10, 10).mean(axis=1))
    visibility(belief, poses)
    base_px = max(results)
    base_s, base = results[base_px]
    print(f"{args.map}: scene information of 100 candidate poses after {args.steps} steps "
          f"({args.threads} threads); baseline {base_px} px")
    for px, (seconds, score) in results.items():
        rel = np.abs(score - base).max() / np.abs(base).max()
        print(f"  {px:3d} px  {seconds:6.2f} s  {base_s / seconds:5.1f}x  max |score - "
              f"baseline| / max score {rel:.3f}  best candidate {int(np.argmax(score))} "
              f"(baseline {int(np.argmax(base))})")


def visibility(belief, poses: np.ndarray) -> None:
    from activescout.belief.nerf import OCCLUSION_SNAP_M

    belief._solid_grid()  # built once per planning step, not part of the comparison
    t0 = time.perf_counter()
    ours = belief.visible_cells_turn(poses)
    ours_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    in_fov = belief._in_fov_turn(poses)
    snapped, which = np.unique(np.round(poses[:, :3] / OCCLUSION_SNAP_M), axis=0,
                               return_inverse=True)
    every = belief.clear_lines(snapped * OCCLUSION_SNAP_M, belief.cell_points_m)
    base = (in_fov & every[which.ravel()]).astype(np.float64)
    base_s = time.perf_counter() - t0
    print(f"visibility of {belief.cell_points_m.shape[0]} cells from {len(poses)} poses: "
          f"{ours_s:.2f} s, every line {base_s:.2f} s ({base_s / ours_s:.1f}x); "
          f"same result: {bool(np.array_equal(ours, base))}")


if __name__ == "__main__":
    main()
