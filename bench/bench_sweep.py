"""How to share the cores: one worker with every core vs one worker per core.

Runs the same small grid (tiny episodes on a synthetic city) with `--workers 1` (the
baseline: one run at a time, all cores' threads) and `--workers N` (N = cores, one thread
each), each into a fresh folder, and prints wall times and the ratio. Start-up of the
worker processes (imports, EGL context) is included, as a user would see it.

    /work/venv/bin/python bench/bench_sweep.py [--seeds 6] [--steps 4]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from activescout.maps import save_city
from activescout.maps.store import MAPS_ENV
from activescout.maps.synthetic import box_city
from activescout.sweep import LocalExecutor, SweepSpec, run_sweep
from activescout.sweep.executors import available_cores


def timed_sweep(spec: SweepSpec, out: Path, workers: int) -> float:
    started = time.perf_counter()
    executor = LocalExecutor(workers=workers)
    try:
        result = run_sweep(spec, out, executor)
    finally:
        executor.close()
    assert result.counts.done == result.counts.total, result.failed
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=4, help="planning steps per run")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    save_city(box_city([(-60, -60, -20, 60, 40), (40, -100, 100, -40, 30)], name="bench"),
              root / "maps" / "bench")
    os.environ[MAPS_ENV] = str(root / "maps")
    settings = dict(planning_steps=args.steps, control_steps=10, survey_images=10,
                    candidates=5, particles=4, width_px=160, height_px=160, turn_steps=4)
    spec = SweepSpec(maps=("bench",), policies=("gt-mi", "gt-map"),
                     seeds=tuple(range(args.seeds)), settings=settings)
    cores = available_cores()
    runs = len(spec.runs())
    print(f"{runs} runs of {spec.runs()[0].config.total_steps} steps, {cores} cores")
    base = timed_sweep(spec, root / "one", 1)
    print(f"--workers 1 ({cores} threads): {base:6.1f} s  ({base / runs:.1f} s/run)")
    many = timed_sweep(spec, root / "many", cores)
    print(f"--workers {cores} (1 thread):  {many:6.1f} s  ({many / runs:.1f} s/run)")
    print(f"speed-up of {cores} workers over 1: {base / many:.2f}x")


if __name__ == "__main__":
    main()
