"""Seed by seed, each setting's tracking error against a baseline's: the picture of
docs/results.md's "Ten new seeds" (several scouts against the default one scout).

    python docs/paired_seeds.py BASELINE LABEL=FOLDERS [LABEL=FOLDERS ...] --out FILE.png \
        [--baseline-label TEXT]

FOLDERS is one or more run folders or folders of runs (a sweep's ``--out``),
comma-separated, each a glob pattern (``runs/flight/w6/*scouts2*``); a pattern that
matches nothing is an error. Runs pair by map and seed. One panel per map: a point per
seed, the baseline's TE mean on x and the setting's on y, with the lines y = x (no gain)
and y = 0.7 x (30 % lower); the legend gives each setting's mean reduction over the
paired seeds.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from glob import glob
from pathlib import Path

import numpy as np

from activescout.errors import UserError
from activescout.report.plots import plt, save, scout_color
from activescout.report.runs import load_runs


def te_by_map_seed(folders: str) -> dict[str, dict[int, float]]:
    """{map: {seed: TE mean in m}} over the complete runs at or below the comma-separated
    glob patterns ``folders``."""
    table: dict[str, dict[int, float]] = defaultdict(dict)
    # a pattern with no match stays as given, so that load_runs names it as missing
    paths = [Path(p) for pattern in folders.split(",") for p in sorted(glob(pattern)) or [pattern]]
    for run in load_runs(paths):
        if run.status == "complete":
            table[run.map][run.seed] = run.tracking_error()["te_mean_m"]
    return table


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("baseline", help="FOLDERS")
    parser.add_argument("settings", nargs="+", help="LABEL=FOLDERS")
    parser.add_argument("--baseline-label", default="baseline")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    base = te_by_map_seed(args.baseline)
    settings = [(label, te_by_map_seed(folders))
                for label, _, folders in (s.partition("=") for s in args.settings)]
    fig, axes = plt.subplots(1, len(base), figsize=(5.2 * len(base), 4.8), squeeze=False)
    for ax, map_name in zip(axes[0], sorted(base), strict=True):
        top = 0.0
        for k, (label, table) in enumerate(settings):
            seeds = sorted(set(base[map_name]) & set(table.get(map_name, {})))
            x = np.array([base[map_name][s] for s in seeds])
            y = np.array([table[map_name][s] for s in seeds])
            cut = 100 * (1 - y.mean() / x.mean())
            ax.scatter(x, y, color=scout_color(k + 1), s=22,
                       label=f"{label}: {cut:.0f} % lower ({len(seeds)} seeds)")
            top = max(top, x.max(), y.max())
        line = np.array([0, 1.05 * top])
        ax.plot(line, line, color="0.4", lw=1, label="no gain")
        ax.plot(line, 0.7 * line, color="0.4", lw=1, ls="--", label="30 % lower")
        ax.set(xlim=(0, line[1]), ylim=(0, line[1]), title=map_name, aspect="equal",
               xlabel=f"TE mean, {args.baseline_label} (m)", ylabel="TE mean, setting (m)")
        ax.legend(fontsize=8, loc="lower right")
    save(fig, args.out.with_suffix(""))


if __name__ == "__main__":
    try:
        main()
    except UserError as error:  # a missing folder, no runs: one line, not a traceback
        sys.exit(f"error: {error}")
