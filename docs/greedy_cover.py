"""How many candidate yaw turns it takes to see the free cells of a city: a greedy set
cover over a pool of random candidates, the views a scout that knew every cell's
visibility and chose the best next turn would need (the exploration experiment's
yardstick; docs/results.md, "What finds the last target").

    python docs/greedy_cover.py [--map philly_cc] [--poses 1000] [--seed 0]

For each rule of what a view sees (the 1 px points, the sprite's cells) it prints the
number of turns that cover 90 / 95 / 99 / 100 % of the free cells some pool turn sees,
and the share of free cells seen from fewer than 2 % of the pool's turns. For 100 of
those rare cells it then prints how often a turn from a waypoint aimed at the cell
(``sample_candidates`` with ``aims_xy_m``, 20 waypoints per cell) sees it, for three
aim radii: what the aimed candidates (``aimed_candidates``) buy.
"""

from __future__ import annotations

import argparse

import numpy as np

from activescout.belief.factory import make_belief
from activescout.episode.config import EpisodeConfig
from activescout.episode.loop import world_for
from activescout.maps.store import load_city
from activescout.planning.candidates import sample_candidates

SHARES = (0.90, 0.95, 0.99, 1.0)
AIM_RADII_M = (50.0, 100.0, 200.0)


def greedy_cover(seen: np.ndarray) -> list[int]:
    """Turns (rows of ``seen``, (V, N) bool) a greedy cover takes to reach each of
    :data:`SHARES` of the coverable columns."""
    left = seen.any(axis=0)
    total, taken, marks = left.sum(), 0, []
    while left.any():
        left &= ~seen[int(np.argmax((seen & left).sum(axis=1)))]
        taken += 1
        marks += [taken] * sum(1 - left.sum() / total >= s for s in SHARES[len(marks):])
    return marks


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--poses", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = EpisodeConfig(map=args.map, policy="gt-mi")
    city = load_city(args.map)
    world = world_for(config, city)
    belief = make_belief(config, world)
    scene = city.scene
    poses = sample_candidates(np.random.default_rng(args.seed), belief,
                              (scene.grid_x_m, scene.grid_y_m), scene.waypoint_altitude_m,
                              args.poses, 1)[:, 0]
    free = ~city.grid.inside_building
    rules = {"1 px points": lambda p: world.visible_cells_turn(p, n_yaws=config.n_yaws),
             "sprite cells": lambda p: world.sprite_cells(p, n_yaws=config.n_yaws)}
    pool_seen = {rule: see(poses) for rule, see in rules.items()}  # (poses, N) each
    print(f"{args.map}: {free.sum()} free cells, {len(poses)} random candidate turns")
    for rule, seen in pool_seen.items():
        seen = seen[:, free]
        rare = (seen.mean(axis=0) < 0.02).mean()
        print(f"  {rule}: turns to cover {' / '.join(f'{s:.0%}' for s in SHARES)} of the "
              f"{seen.any(axis=0).sum()} cells seen: {' / '.join(map(str, greedy_cover(seen)))}; "
              f"{rare:.1%} of free cells seen from under 2 % of the turns")
    rng = np.random.default_rng(args.seed + 1)
    for rule, see in rules.items():
        pool_share = pool_seen[rule].mean(axis=0)
        rare = np.flatnonzero(free.ravel() & (pool_share < 0.02))
        cells = rng.choice(rare, size=min(100, len(rare)), replace=False)
        line = []
        for radius_m in AIM_RADII_M:
            aims = np.repeat(city.grid.centres_m[cells], 20, axis=0)
            aimed = sample_candidates(rng, belief, (scene.grid_x_m, scene.grid_y_m),
                                      scene.waypoint_altitude_m, len(aims), 1, aims_xy_m=aims,
                                      aim_radius_m=radius_m)[:, 0]
            hit = see(aimed)[np.arange(len(aims)), np.repeat(cells, 20)].reshape(-1, 20)
            line.append(f"{radius_m:.0f} m: {hit.mean():.1%} (none of 20: "
                        f"{(~hit.any(axis=1)).mean():.0%})")
        print(f"  {rule}, {len(cells)} of the rare cells, seen by a turn aimed within "
              + "; ".join(line))


if __name__ == "__main__":
    main()
