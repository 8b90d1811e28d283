"""Time one full episode and break it down by phase.

    python bench/bench_episode.py [--policy gt-mi] [--map philly_cc] [--planning-steps 40]

Runs the paper's protocol (4 active targets, seed 88) into a temporary folder and
prints wall time, the per-phase totals from the metrics table (render, filter,
planning, trajectory, recording, ...) and the ratio of the wall time to the budget of
the issue (5 minutes for gt-mi on this 2-core machine; 30 minutes for nerf-mi).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode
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
    args = parser.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    config = EpisodeConfig(
        map=args.map, policy=args.policy, planning_steps=args.planning_steps, seed=args.seed,
        **parse_sets(args.set),
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_episode(config, Path(tmp) / "run")
        wall_s = time.perf_counter() - t0
        metrics = pd.read_csv(Path(tmp) / "run" / "metrics.csv")
    phases = {c[5:-2]: metrics[c].sum() for c in metrics.columns if c.startswith("time_")}
    if "belief_train_s" in metrics:  # the NeRF's update: training, then its PSNR
        phases["  of which train"] = metrics["belief_train_s"].sum()
        phases["  of which psnr"] = metrics["belief_eval_s"].sum()
    print(
        f"{args.policy} on {args.map}: {summary['steps']} control steps in {wall_s:.1f} s "
        f"({wall_s / summary['steps'] * 1e3:.0f} ms/step); TE mean {summary['te_mean_m']:.1f} m"
    )
    for phase, seconds in sorted(phases.items(), key=lambda kv: -kv[1]):
        print(f"  {phase:<14} {seconds:8.1f} s  {100 * seconds / wall_s:5.1f} %")
    other = wall_s - sum(v for k, v in phases.items() if not k.startswith(" "))
    print(f"  {'other':<14} {other:8.1f} s  {100 * other / wall_s:5.1f} %")
    budget = BUDGET_S[args.policy] * args.planning_steps / 40
    print(f"wall / budget = {wall_s / budget:.2f} (budget {budget:.0f} s)")


if __name__ == "__main__":
    main()
