"""The cost of several scouts: one episode with K = 1, then with each K asked for, the
same seed and settings, and the ratio of each wall time to the K = 1 one.

    python bench/bench_scouts.py [--policy gt-mi] [--map philly_cc] [--scouts 2,3]
                                 [--planning-steps 10] [--joint greedy]

Prints per run the wall time, the per-phase totals from metrics.csv (render, filter,
visibility, planning, trajectory, recording) and the ratio to K = 1 (issue 21's aim:
K = 2 under 2x). Runs without images, into a temporary folder; the CPU model is printed
with the numbers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode
from activescout.nerf.precision import cpu_info

PHASES = ("render", "filter", "visibility", "planning", "trajectory", "recording")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--policy", default="gt-mi")
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--scouts", default="2", help="comma-separated K > 1 to time")
    parser.add_argument("--planning-steps", type=int, default=10)
    parser.add_argument("--seed", type=int, default=72)
    parser.add_argument("--joint", default="greedy")
    args = parser.parse_args()
    cpu = cpu_info()
    print(f"CPU: {cpu['model']} (flags: {', '.join(cpu['flags']) or 'no amx_bf16 / avx512_bf16'})")
    counts = [1] + [int(k) for k in args.scouts.split(",")]
    base_s = None
    with tempfile.TemporaryDirectory() as tmp:
        for k in counts:
            config = EpisodeConfig(map=args.map, policy=args.policy, seed=args.seed,
                                   planning_steps=args.planning_steps, scouts=k,
                                   joint=args.joint, record_images=False)
            t0 = time.perf_counter()
            summary = run_episode(config, Path(tmp) / f"k{k}")
            wall_s = time.perf_counter() - t0
            base_s = base_s or wall_s
            metrics = pd.read_csv(Path(tmp) / f"k{k}" / "metrics.csv")
            phases = "  ".join(f"{p} {metrics[f'time_{p}_s'].sum():6.1f}" for p in PHASES
                               if f"time_{p}_s" in metrics)
            print(f"K={k}: {wall_s:6.1f} s  ratio to K=1 {wall_s / base_s:4.2f}  "
                  f"TE mean {summary['te_mean_m']:6.1f} m  |  {phases}")


if __name__ == "__main__":
    main()
