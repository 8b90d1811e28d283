"""One planning step through the NeRF belief: scene information of the candidates by
the resolution of the scoring renders, and the candidates' visibility of the filter
cells.

    python bench/bench_scene_scoring.py [--map philly_cc] [--steps 50] [--threads 1]

Trains the NeRF belief on the episode's 30-image survey, samples one planning step's
candidates (10 waypoints x 10 particles), and scores them at 16 px (the baseline) and
lower: seconds, the speed-up, and how well each resolution's candidate scores agree
with the baseline's (largest relative difference, same best candidate). Visibility:
occlusion lines from every snapped origin to every cell (the baseline) against only the
lines to cells some pose of that origin sees within range (the ``render`` path) and
against line of sight over the solid grid's column tops (``heightfield``, the default),
with the agreement of the two on the (pose, cell) pairs in view.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from activescout.belief.factory import nerf_belief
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
    belief = nerf_belief(config, city)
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
    visibility(belief, poses, world)
    base_px = max(results)
    base_s, base = results[base_px]
    print(f"{args.map}: scene information of 100 candidate poses after {args.steps} steps "
          f"({args.threads} threads); baseline {base_px} px")
    for px, (seconds, score) in results.items():
        rel = np.abs(score - base).max() / np.abs(base).max()
        print(f"  {px:3d} px  {seconds:6.2f} s  {base_s / seconds:5.1f}x  max |score - "
              f"baseline| / max score {rel:.3f}  best candidate {int(np.argmax(score))} "
              f"(baseline {int(np.argmax(base))})")


def visibility(belief, poses: np.ndarray, world: World) -> None:
    """The candidates' visibility three ways in one run: the voxel march over every
    (snapped origin, cell) line (the baseline), the march over only the lines some pose
    of that origin sees within range (``visibility="render"``), and line of sight over
    the column tops of the solid grid (``"heightfield"``, the default; its numba
    compile is left out, the build of the column tops from the grid is in)."""
    from activescout.belief.nerf import OCCLUSION_SNAP_M

    belief._solid_grid()  # built once per planning step, not part of the comparison
    belief.visibility = "heightfield"
    belief.visible_cells_turn(poses[:1])  # compile the kernel
    belief._columns = None  # as after new images: the column tops are rebuilt
    t0 = time.perf_counter()
    columns = belief.visible_cells_turn(poses) > 0
    columns_s = time.perf_counter() - t0
    belief.visibility = "render"
    t0 = time.perf_counter()
    march = belief.visible_cells_turn(poses) > 0
    march_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    in_fov = belief._in_fov_turn(poses)
    snapped, which = np.unique(np.round(poses[:, :3] / OCCLUSION_SNAP_M), axis=0,
                               return_inverse=True)
    every = belief.clear_lines(snapped * OCCLUSION_SNAP_M, belief.cell_points_m)
    base = in_fov & every[which.ravel()]
    base_s = time.perf_counter() - t0
    exact = in_fov & belief.clear_lines(poses[:, :3], belief.cell_points_m, in_fov)
    belief.visibility = "heightfield"
    n_view = int(in_fov.sum())
    print(f"visibility of {belief.cell_points_m.shape[0]} cells from {len(poses)} poses "
          f"({n_view} (pose, cell) pairs in view, {march[in_fov].mean():.1%} of them seen "
          "by the march):")
    print(f"  march, every line (baseline)  {base_s:6.3f} s")
    print(f"  march, lines in view (render) {march_s:6.3f} s  {base_s / march_s:6.1f}x  "
          f"same result: {bool(np.array_equal(march, base))}")
    print(f"  column tops (heightfield)     {columns_s:6.3f} s  {base_s / columns_s:6.1f}x  "
          f"({march_s / columns_s:.1f}x the render path)")
    # the city's own answer where the pose is free in the city too (the candidates are
    # free in the belief, which has not seen every building)
    free = world.city.is_free(poses[:, :3])
    truth = np.zeros_like(in_fov)
    truth[free] = world.visible_cells_turn(poses[free], n_yaws=belief.n_yaws,
                                           intrinsics=belief.scoring_intrinsics,
                                           max_range_m=belief.detection_range_m)
    in_city = in_fov & free[:, None]
    print("  agreement on in-view pairs (only the first sees, only the second):")
    for name, a, b, pairs in (
            ("heightfield vs render", columns, march, in_fov),
            ("heightfield vs the march from exact positions", columns, exact, in_fov),
            (f"heightfield vs the city ({free.sum()} free poses)", columns, truth, in_city),
            ("render vs the city", march, truth, in_city)):
        print(f"    {name:<46} {agree(a, b, pairs)}")


def agree(a: np.ndarray, b: np.ndarray, in_view: np.ndarray) -> str:
    """The share of in-view pairs where a and b agree, and the counts of each side's
    extra seen pairs."""
    return (f"{(a == b)[in_view].mean():6.2%} ({int((a & ~b & in_view).sum())}, "
            f"{int((b & ~a & in_view).sum())})")


if __name__ == "__main__":
    main()
