"""What the stretch-by-stretch tables of docs/results.md read from recorded runs: the
error by stretch of the episode, the targets' move and the detections (the several-
scouts control), and for scouts that score scene terms and ran with the true map's
audit, how often the scene terms changed the choice and how much of the truth's best
detection information the choice kept.

    python docs/episode_stats.py FOLDER [FOLDER ...] [--seeds 72,80,88]

A folder is a run folder or holds run folders (a sweep's ``--out``). One line per group
of runs with the same map, policy, target policy, scouts, joint rule, lambda, NeRF
training (steps a phase, pretraining steps), ``nerf_ground``, ``hiding_model``,
``flight_cost`` (None: recorded before the field) and candidates a scout; runs not
complete (still running, killed) are left out with a line on stderr. Means over its runs of

* the mean tracking error (posterior mean) over control steps 0-300, 300-600, 600-900
  and 900 to the end;
* the targets' move per planning step: the straight distance from where a target
  stands at the end of one planning step to where it stands at the end of the next,
  so a random walk's back-and-forth does not count;
* the detections per run (target-steps with a detection);
* with ``audit_true_map``: the share of planning steps, first ten / the rest, where the
  chosen candidate is not the one with the most detection information (the scene
  terms changed the choice), and the chosen candidate's true detection information as
  a share of the truth's best candidate's; and over the whole run the steps where the
  choice is the truth's best, the true detection information lost (the best's minus
  the chosen's, summed over the steps, as a share of the best's summed) and the mean
  rank correlation (Spearman) of the scout's and the truth's detection scores (the
  audit table).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

STRETCHES = ((0, 300), (300, 600), (600, 900), (900, None))
GROUP = ("map", "policy", "target_policy", "scouts", "joint", "lambda_", "nerf_steps",
         "pretrain_steps", "nerf_ground", "hiding_model", "flight_cost", "candidates")


def tracking(metrics: pd.DataFrame) -> list[float]:
    """Error by stretch, the targets' move per planning step (m), detections."""
    n_targets = sum(c.startswith("error_mean_m_") for c in metrics.columns)
    error_m = metrics[[f"error_mean_m_{i}" for i in range(n_targets)]].to_numpy().mean(axis=1)
    xy_m = np.stack([metrics[[f"true_x_{i}", f"true_y_{i}"]].to_numpy()
                     for i in range(n_targets)], axis=1)
    ends = xy_m[metrics.groupby("planning_step").tail(1).index.to_numpy()]
    move_m = np.linalg.norm(np.diff(ends, axis=0), axis=2).mean()
    detections = metrics["detected"].dropna().astype(str).str.split().str.len().sum()
    return [error_m[a:b].mean() for a, b in STRETCHES] + [move_m, float(detections)]


def audit(planning: pd.DataFrame) -> list[float]:
    """Scene-changed share and chosen / truth's best, over planning steps < 10 and >= 10."""
    rows = []
    for step, candidates in planning[planning.scout == 0].groupby("planning_step"):
        chosen = candidates[candidates.chosen == 1]
        if len(chosen) != 1:  # the scout held
            continue
        chosen = chosen.iloc[0]
        most_detection = candidates.loc[candidates.detection_sum.idxmax(), "candidate"]
        true = candidates.detection_sum_true
        rho = stats.spearmanr(candidates.detection_sum, true).statistic
        rows.append((step, chosen.candidate != most_detection, chosen.detection_sum_true
                     / true.max(), chosen.detection_sum_true == true.max(), true.max(),
                     chosen.detection_sum_true, rho))
    rows = np.array(rows, dtype=float)
    early = rows[:, 0] < 10
    return [rows[early, 1].mean(), rows[~early, 1].mean(),
            rows[early, 2].mean(), rows[~early, 2].mean(), rows[:, 3].sum(),
            1.0 - rows[:, 5].sum() / rows[:, 4].sum(), np.nanmean(rows[:, 6])]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folders", type=Path, nargs="+")
    parser.add_argument("--seeds", type=lambda text: {int(s) for s in text.split(",")},
                        help="only the runs of these seeds (comma-separated)")
    args = parser.parse_args()
    groups = defaultdict(list)
    for folder in args.folders:
        for run_dir in sorted(p.parent for p in [*folder.glob("metrics.csv"),
                                                  *folder.glob("*/metrics.csv")]):
            config = json.loads((run_dir / "config.json").read_text())["config"]
            if args.seeds and config["seed"] not in args.seeds:
                continue
            summary = run_dir / "summary.json"
            if not summary.is_file() or json.loads(summary.read_text())["status"] != "complete":
                print(f"{run_dir}: not complete, left out", file=sys.stderr)
                continue
            row = tracking(pd.read_csv(run_dir / "metrics.csv"))
            if config.get("audit_true_map"):
                row += audit(pd.read_csv(run_dir / "planning.csv"))
            groups[tuple(config.get(k) for k in GROUP)].append(row)
    for key, rows in sorted(groups.items(), key=lambda kv: str(kv[0])):
        width = min(len(r) for r in rows)
        mean = np.mean([r[:width] for r in rows], axis=0)
        line = (f"{' '.join(map(str, key))} ({len(rows)} runs): error by stretch "
                f"{' / '.join(f'{e:.1f}' for e in mean[:4])}, targets' move {mean[4]:.0f} m, "
                f"detections {mean[5]:.0f}")
        if width > 6:
            line += (f"; scene changed the choice {mean[6]:.2f} / {mean[7]:.2f}, "
                     f"chosen / truth's best {mean[8]:.2f} / {mean[9]:.2f}; per run: the "
                     f"truth's best chosen {mean[10]:.1f} steps, loss {mean[11]:.1%}, "
                     f"Spearman {mean[12]:.2f}")
        print(line)


if __name__ == "__main__":
    main()
