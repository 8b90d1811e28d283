"""How much of what the true map sees a NeRF scout's visibility sees, by range: the
occupancy grid of a recorded nerf-* run (its ``nerf.pt``) against the simulator's line of
sight, for each rule of what hides a cell (``nerf_occluders``), from the same random
candidate turns (docs/results.md, "The NeRF's visibility against the truth").

    python docs/nerf_visibility.py RUN_DIR [--poses 40] [--seed 0] [--checkpoint nerf.pt]
                                           [--known-ground]

For each range band it prints the share of (pose, cell) pairs in view that the truth
sees, the share the NeRF's rule sees, the pairs where the two agree, and those seen by
the NeRF's rule alone (it looks through something real) or by the truth alone (it
hides something visible). The grid is the run's last one: by then the scout has seen
most of the city, so what is left is the rule, not the unexplored space.
``--checkpoint pretrain_nerf.pt`` reads an offline run's grid as its episode starts
(the pretraining flight's).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from activescout.belief.factory import ground_truth_belief
from activescout.belief.nerf import NerfBelief
from activescout.episode.config import EpisodeConfig
from activescout.episode.loop import world_for
from activescout.maps.store import load_city
from activescout.nerf import NerfEnsemble
from activescout.planning.candidates import sample_candidates
from activescout.sensing import NERF_OCCLUDERS

BANDS_M = ((0, 250), (250, 500), (500, 750), (750, 1000))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--poses", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--known-ground", action="store_true",
                        help="also nerf_ground = known: the bare ground hides nothing")
    parser.add_argument("--checkpoint", default="nerf.pt",
                        help="the NeRF file in RUN_DIR (pretrain_nerf.pt: an offline run's start)")
    args = parser.parse_args()
    recorded = json.loads((args.run_dir / "config.json").read_text())["config"]
    config = EpisodeConfig(**recorded)
    city = load_city(config.map)
    world = world_for(config.override(policy="gt-mi", pretrain_steps=0), city)
    truth = ground_truth_belief(config, world)
    nerf = NerfEnsemble.load(args.run_dir / args.checkpoint, map_name=city.name)
    scene = city.scene
    poses = sample_candidates(np.random.default_rng(args.seed), truth,
                              (scene.grid_x_m, scene.grid_y_m), scene.waypoint_altitude_m,
                              args.poses, 1)[:, 0]
    seen_true = truth.visible_cells_turn(poses) > 0
    print(f"{args.run_dir.name}, {args.checkpoint}: {len(poses)} candidate turns free in "
          f"the true map")
    print(f"  the grid's ground layer tops out at {nerf.occupancy.ground_top_m:.2f} m; the "
          f"cells stand at {scene.cell_altitude(config.cell_altitude_m):.2f} m")
    rules = [(o, "observed") for o in NERF_OCCLUDERS]
    if args.known_ground:
        rules.append(("closed", "known"))
    for occluders, ground in rules:
        belief = NerfBelief(nerf, scene, city.grid, steps_per_phase=0,
                            scoring_intrinsics=truth.visibility_intrinsics,
                            n_yaws=config.n_yaws, detection_range_m=world.seen_range_m,
                            cell_altitude_m=config.cell_altitude_m, occluders=occluders,
                            ground=ground)
        in_view = belief._in_fov_turn(poses)
        seen = belief.visible_cells_turn(poses) > 0
        range_m = np.linalg.norm(poses[:, None, :3] - belief.cell_points_m[None], axis=-1)
        for lo, hi in BANDS_M:
            band = in_view & (range_m >= lo) & (range_m < hi)
            t, n = seen_true[band], seen[band]
            label = occluders if ground == "observed" else f"{occluders}, {ground} ground"
            print(f"  {label:8s} {lo:4d}-{hi:4d} m: truth sees {t.mean():.3f}, the NeRF "
                  f"{n.mean():.3f} ({n.mean() / max(t.mean(), 1e-12):.0%} of it); agree "
                  f"{(t == n).mean():.3f}; NeRF alone {(n & ~t).mean():.3f}, truth alone "
                  f"{(t & ~n).mean():.3f}")


if __name__ == "__main__":
    main()
