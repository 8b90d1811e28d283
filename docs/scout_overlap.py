"""How much two scouts' chosen views overlap: for every planning step of recorded
two-scout runs, the share of the filter cells scout 1's chosen yaw turn sees that scout
0's chosen turn sees too (the true map's line of sight), by joint planning rule
(docs/results.md, "The control: targets that do not hide").

    python docs/scout_overlap.py FOLDER [FOLDER ...]

A folder holds run folders (a sweep's ``--out``); runs with other than two scouts are
skipped. Each row prints, per map, target policy and rule, the mean over runs of that
share, of the intersection over the union of the two views, and of the median distance
between the two waypoints. The turns are scored at the recorded waypoints (no pose
particles, no leg views), so they show where the views fall, not the planner's scores.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd

from activescout.belief.factory import ground_truth_belief
from activescout.episode.config import EpisodeConfig
from activescout.episode.loop import world_for
from activescout.maps.store import load_city

POSE_COLUMNS = ["x_m", "y_m", "z_m", "yaw_deg", "pitch_deg"]


def chosen_turns(planning: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(S, 5) and (S, 5): the chosen waypoints of scouts 0 and 1 at the S planning steps
    where both chose one (a scout that held has no chosen row)."""
    chosen = planning[planning.chosen == 1].sort_values(["planning_step", "scout"])
    both = chosen.groupby("planning_step").filter(lambda g: set(g.scout) == {0, 1})
    poses = both[POSE_COLUMNS].to_numpy()
    return poses[0::2], poses[1::2]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folders", type=Path, nargs="+")
    args = parser.parse_args()
    truths = {}
    by_rule = defaultdict(list)  # (map, target policy, joint) -> [(share, iou, distance)]
    for folder in args.folders:
        for run_dir in sorted(p.parent for p in folder.glob("*/planning.csv")):
            config = EpisodeConfig(**json.loads((run_dir / "config.json").read_text())["config"])
            if config.scouts != 2:
                continue
            if config.map not in truths:
                world = world_for(config.override(policy="gt-mi"), load_city(config.map))
                truths[config.map] = ground_truth_belief(config, world)
            first, second = chosen_turns(pd.read_csv(run_dir / "planning.csv"))
            seen_first = truths[config.map].visible_cells_turn(first) > 0
            seen_second = truths[config.map].visible_cells_turn(second) > 0
            both = (seen_first & seen_second).sum(axis=1)
            share = both / np.maximum(seen_second.sum(axis=1), 1)
            iou = both / np.maximum((seen_first | seen_second).sum(axis=1), 1)
            distance_m = np.hypot(*(first[:, :2] - second[:, :2]).T)
            by_rule[(config.map, config.target_policy, config.joint)].append(
                (share.mean(), iou.mean(), np.median(distance_m)))
    for (map_name, targets, joint), rows in sorted(by_rule.items()):
        share, iou, distance_m = np.mean(rows, axis=0)
        print(f"{map_name} {targets} {joint} ({len(rows)} runs): scout 1's turn seen by "
              f"scout 0's too {share:.3f}, IoU {iou:.3f}, waypoints {distance_m:.0f} m apart")


if __name__ == "__main__":
    main()
