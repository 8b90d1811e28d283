"""Time `activescout report` over a sweep of full-length runs (the issue: 30 runs < 1 min).

    python bench/bench_report.py [--runs 30] [--steps 1230] [--no-plots]

Writes ``--runs`` run folders of the paper's length (30 survey + 40 x 30 steps, 4
targets) through the real recording class (``CsvTable``) with every documented metrics
column (random-walk targets and estimates; no MCAP: the report reads tables only), then
times:

- the baseline: read every metrics.csv with the standard ``csv`` module and compute the
  TE in Python, row by row (the obvious way);
- ``load_runs`` + Table II (pandas);
- the whole report (tables, Figure 5 and trajectory plots per run, comparison plot;
  PNG + PDF), on philly_cc's footprints when that map is built.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from activescout.camera import POSE_FIELDS
from activescout.recording import run_folder as rf
from activescout.report.build import write_report
from activescout.report.runs import load_runs
from activescout.report.table import runs_table, tracking_table

POLICIES = ("gt-mi", "gt-map", "nerf-mi")


def write_fake_run(folder: Path, policy: str, seed: int, steps: int, rng) -> None:
    folder.mkdir(parents=True)
    m, survey = 4, 30
    config = {
        "map": "philly_cc",
        "policy": policy,
        "target_policy": "active",
        "seed": seed,
        "targets": m,
        "survey_images": survey,
        "control_steps": 30,
    }
    rf.write_json(folder / rf.CONFIG, {"config": config})
    true = np.cumsum(rng.normal(0, 10, (steps, m, 2)), axis=0)
    est = true + rng.gamma(1.0, 60.0, (steps, m, 1)) * rng.normal(0, 1, (steps, m, 2))
    err = np.linalg.norm(true - est, axis=-1)
    pose = np.column_stack(
        [
            np.cumsum(rng.normal(0, 5, (steps, 2)), axis=0),
            rng.uniform(50, 150, steps),
            rng.uniform(-180, 180, steps),
            rng.uniform(-90, 0, steps),
        ]
    )
    table = rf.CsvTable(folder / rf.METRICS)
    for t in range(steps):
        k = -1 if t < survey else (t - survey) // 30
        row = {"step": t, "planning_step": k, "phase": "survey" if k < 0 else "plan"}
        row.update(dict(zip(POSE_FIELDS, pose[t], strict=True)))
        for i in range(m):
            row.update(
                {
                    f"true_x_{i}": true[t, i, 0],
                    f"true_y_{i}": true[t, i, 1],
                    f"est_x_{i}": est[t, i, 0],
                    f"est_y_{i}": est[t, i, 1],
                    f"error_m_{i}": err[t, i],
                }
            )
        row.update({"mean_error_m": err[t].mean(), "detected": "1 3", "seen_fraction": 0.5})
        row.update(
            {f"time_{p}_s": 0.01 for p in ("targets", "render", "filter", "belief", "recording")}
        )
        first = t >= survey and (t - survey) % 30 == 0
        row.update(
            {
                "chosen_score": 1.0 if first else np.nan,
                **{
                    f"time_{p}_s": 0.1 if first else 0.0
                    for p in ("belief_update", "planning", "trajectory")
                },
            }
        )
        if policy.startswith("nerf"):
            row["belief_psnr"] = 18 + k * 0.1 if first else np.nan
        table.write(row)
    table.close()
    rf.write_json(folder / rf.SUMMARY, {"status": "complete", "steps": steps, **config})


def baseline(folders: list[Path]) -> list[float]:
    """stdlib csv, a Python loop over rows: the TE mean per run."""
    out = []
    for folder in folders:
        with open(folder / rf.METRICS, newline="") as f:
            rows = list(csv.DictReader(f))
        cols = [c for c in rows[0] if c.startswith("error_m_")]
        out.append(float(np.mean([np.mean([float(r[c]) for r in rows]) for c in cols])))
    return out


def _cpu_s() -> float:
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--steps", type=int, default=30 + 40 * 30)
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "sweep"
        folders = []
        for k in range(args.runs):
            folder = root / f"run{k:02d}"
            write_fake_run(folder, POLICIES[k % 3], 72 + 8 * (k // 3), args.steps, rng)
            folders.append(folder)
        t0 = time.perf_counter()
        base = baseline(folders)
        t_base = time.perf_counter() - t0
        t0 = time.perf_counter()
        runs = load_runs([root])
        table = tracking_table(runs_table(runs))
        t_tables = time.perf_counter() - t0
        ours = [r.tracking_error()["te_mean_m"] for r in runs]
        assert np.allclose(sorted(base), sorted(ours)), "baseline and report disagree"
        cpu0 = _cpu_s()
        t0 = time.perf_counter()
        report = write_report(
            [root], Path(tmp) / "out", plots_per_run=not args.no_plots, jobs=args.jobs
        )
        t_report = time.perf_counter() - t0
        cpu_report = _cpu_s() - cpu0
    print(f"{args.runs} runs x {args.steps} steps, {len(table)} table rows")
    print(f"baseline (csv module, Python loop): {t_base:6.2f} s")
    print(
        f"load_runs + Table II (pandas):      {t_tables:6.2f} s   "
        f"({t_base / t_tables:.1f}x faster than the baseline)"
    )
    print(
        f"whole report ({len(report.files)} files):        {t_report:6.2f} s   "
        f"(budget 60 s: {t_report / 60:.2f} of it)"
    )
    print(
        f"  CPU time of the whole report (this process + workers): {cpu_report:.1f} s; "
        f"load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
