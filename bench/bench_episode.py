"""Time one full episode and break it down by phase.

    python bench/bench_episode.py [--policy gt-mi] [--map philly_cc] [--planning-steps 40]
    python bench/bench_episode.py --policy nerf-mi --threads 1
    python bench/bench_episode.py --run-dir runs/RUN     # a run recorded before
    python bench/bench_episode.py --visibility render    # the render-based visibility

Runs the paper's protocol (4 active targets, seed 88) into a temporary folder and
prints wall time, the per-phase totals from the metrics table (render, filter,
planning, trajectory, recording, ...) and the ratio of the wall time to the budget of
the issue (5 minutes for gt-mi on 2 cores; 30 minutes for nerf-mi).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode
from activescout.sensing import VISIBILITY_METHODS
from activescout.sweep import parse_sets

BUDGET_S = {"gt-mi": 300.0, "gt-map": 300.0, "nerf-mi": 1800.0, "nerf-map": 1800.0}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--policy", default="gt-mi")
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--planning-steps", type=int, default=40)
    parser.add_argument("--seed", type=int, default=88)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="any other EpisodeConfig field, e.g. --set nerf_steps=100")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: the cores)")
    parser.add_argument("--visibility", choices=VISIBILITY_METHODS, default=None,
                        help="the config's visibility: how the cells a view sees are "
                        "decided (default: heightfield; render: the reference paths)")
    parser.add_argument("--run-dir", type=Path, default=None,
                        help="break down a recorded run instead of running one")
    args = parser.parse_args()
    if args.run_dir:
        summary = json.loads((args.run_dir / "summary.json").read_text())
        config = json.loads((args.run_dir / "config.json").read_text())["config"]
        breakdown(summary, config, pd.read_csv(args.run_dir / "metrics.csv"), summary["wall_s"])
        return
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    config = EpisodeConfig(
        map=args.map, policy=args.policy, planning_steps=args.planning_steps, seed=args.seed,
        **parse_sets(args.set),
    ).override(visibility=args.visibility)
    print(f"visibility: {config.visibility}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_episode(config, Path(tmp) / "run")
        wall_s = time.perf_counter() - t0
        metrics = pd.read_csv(Path(tmp) / "run" / "metrics.csv")
    breakdown(summary, config.to_dict(), metrics, wall_s)


def breakdown(summary: dict, config: dict, metrics: pd.DataFrame, wall_s: float) -> None:
    phases = {c[5:-2]: metrics[c].sum() for c in metrics.columns if c.startswith("time_")}
    print(
        f"{config['policy']} on {config['map']}: {summary['steps']} control steps in "
        f"{wall_s:.1f} s ({wall_s / summary['steps'] * 1e3:.0f} ms/step); "
        f"TE mean {summary['te_mean_m']:.1f} m"
    )
    for phase, seconds in sorted(phases.items(), key=lambda kv: -kv[1]):
        print(f"  {phase:<14} {seconds:8.1f} s  {100 * seconds / wall_s:5.1f} %")
        if phase == "belief_update" and "belief_train_s" in metrics:  # the NeRF's update
            for part, column in (("training", "belief_train_s"), ("PSNR", "belief_eval_s")):
                part_s = metrics[column].sum()
                print(f"    {part:<12} {part_s:8.1f} s  {100 * part_s / wall_s:5.1f} %")
    other = wall_s - sum(phases.values())
    print(f"  {'other':<14} {other:8.1f} s  {100 * other / wall_s:5.1f} %")
    budget = BUDGET_S[config["policy"]] * config["planning_steps"] / 40
    print(f"wall / budget = {wall_s / budget:.2f} (budget {budget:.0f} s)")


if __name__ == "__main__":
    main()
