"""The report's figures: the paper's Figure 5 tracking-error plot, the trajectory plot,
PSNR per planning step, and a comparison of policies. Matplotlib, Agg backend; every
figure is written as PNG and PDF.

Target ``i`` has the same colour in every figure (``target_color``), as in the paper.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from activescout.report.runs import Run  # noqa: E402

DPI = 110
FORMATS = ("png", "pdf")
SCOUT_COLOR = "#1f4fd1"
BUILDING_COLOR = "#b9b9b9"
MAX_ALPHA = 0.3  # the max-over-targets curve, in light opacity (paper, Figure 5)


def scout_color(k: int):
    """Scout 0 in the scout blue; scouts 1, 2, ... in dark hues apart from the targets'."""
    if k == 0:
        return matplotlib.colors.to_rgb(SCOUT_COLOR)
    palette = plt.get_cmap("Dark2").colors
    return palette[(k - 1) % len(palette)]


def target_color(i: int):
    palette = plt.get_cmap("tab10").colors
    # tab10 without its blue (index 0): blue is the scout's colour
    return palette[1:][i % 9]


def save(fig, base: Path) -> list[Path]:
    """Write ``base.png`` and ``base.pdf``; close the figure."""
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        path = base.with_suffix(f".{fmt}")
        fig.savefig(path, dpi=DPI, bbox_inches="tight")
        paths.append(path)
    plt.close(fig)
    return paths


def _title(run: Run) -> str:
    status = "" if run.status == "complete" else f" [{run.status}, {run.steps} steps]"
    return f"{run.map} · {run.method} vs {run.target_policy} targets · seed {run.seed}{status}"


def _colored_steps(ax, steps, values, owners, alpha: float, width: float) -> None:
    """A curve whose stretch from step t to t+1 has the colour of the target at t.

    Consecutive steps of one target are one polyline (a few dozen paths per plot rather
    than one per step: the PDF stays small and fast to write)."""
    points = np.column_stack([steps, values])
    starts = np.concatenate([[0], np.flatnonzero(np.diff(owners)) + 1])
    ends = np.append(starts[1:], len(steps) - 1)  # each piece runs on to the next start
    pieces = [points[a : b + 1] for a, b in zip(starts, ends, strict=True)]
    colors = [(*target_color(int(owners[a])), alpha) for a in starts]
    ax.add_collection(LineCollection(pieces, colors=colors, linewidths=width))
    if len(steps) == 1:
        ax.scatter(steps, values, color=[target_color(int(owners[0]))], alpha=alpha, s=8)


def _survey_band(ax, run: Run) -> None:
    if run.survey_steps > 0:
        ax.axvspan(-0.5, run.survey_steps - 0.5, color="0.93", zorder=0, lw=0)
        ax.text(
            run.survey_steps / 2,
            0.98,
            "survey",
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
            color="0.4",
        )


def tracking_error_figure(run: Run):
    """Figure 5 style: per step the minimum error over targets in full opacity and the
    maximum in light opacity, each coloured by the target it belongs to."""
    errors = run.errors_m()
    steps = run.metrics["step"].to_numpy()
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    _survey_band(ax, run)
    if len(steps):
        low, high = errors.argmin(axis=1), errors.argmax(axis=1)
        rows = np.arange(len(steps))
        _colored_steps(ax, steps, errors[rows, high], high, MAX_ALPHA, 1.6)
        _colored_steps(ax, steps, errors[rows, low], low, 1.0, 1.8)
        ax.set_xlim(steps.min() - 0.5, steps.max() + 0.5)
        ax.set_ylim(0, max(1.0, float(np.nanmax(errors))) * 1.05)
    handles = [
        Line2D([], [], color=target_color(i), lw=2, label=f"target {i}") for i in run.target_ids
    ]
    handles += [
        Line2D([], [], color="k", lw=1.8, label="min over targets"),
        Line2D([], [], color="k", lw=1.6, alpha=MAX_ALPHA, label="max over targets"),
    ]
    ax.legend(handles=handles, fontsize=8, ncol=2, loc="upper right", framealpha=0.9)
    te = run.tracking_error()
    ax.set_title(
        f"{_title(run)}\nTE mean {te['te_mean_m']:.1f} m, min {te['te_min_m']:.1f} m,"
        f" max {te['te_max_m']:.1f} m",
        fontsize=9,
    )
    ax.set_xlabel("control step")
    ax.set_ylabel("tracking error |true − estimate| (m)")
    ax.grid(alpha=0.3)
    return fig


def trajectory_figure(run: Run, city=None):
    """Top view: building footprints (grey), the scout's path, the targets' paths from
    start (x) to end (o) and the final estimates (diamonds)."""
    m = run.metrics
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    if city is not None:
        polys = [np.asarray(b.footprint.exterior.coords)[:, :2] for b in city.buildings]
        ax.add_collection(
            PolyCollection(
                polys,
                facecolors=BUILDING_COLOR,
                edgecolors="0.6",
                linewidths=0.3,
                zorder=1,
                rasterized=True,  # thousands of footprints: an image inside the PDF
            )
        )
        (x0, x1), (y0, y1) = city.scene.grid_x_m, city.scene.grid_y_m
        ax.add_patch(
            plt.Rectangle(
                (x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", ec="0.5", lw=0.8, zorder=1
            )
        )
    handles = []
    if len(m):
        ax.plot(m["x_m"], m["y_m"], color=SCOUT_COLOR, lw=1.6, zorder=4)
        ax.plot(m["x_m"].iloc[0], m["y_m"].iloc[0], "^", color=SCOUT_COLOR, ms=8, zorder=5)
        handles.append(Line2D([], [], color=SCOUT_COLOR, lw=1.6, marker="^", label="scout"))
        for i in run.target_ids:
            c = target_color(i)
            tx, ty = m[f"true_x_{i}"].to_numpy(), m[f"true_y_{i}"].to_numpy()
            ax.plot(tx, ty, color=c, lw=1.2, alpha=0.85, zorder=3)
            ax.plot(tx[0], ty[0], "x", color="k", ms=6, zorder=5)
            ax.plot(tx[-1], ty[-1], "o", color=c, mec="k", ms=6, zorder=5)
            ax.plot(
                m[f"est_x_{i}"].iloc[-1],
                m[f"est_y_{i}"].iloc[-1],
                "D",
                color=c,
                mec="k",
                ms=6,
                alpha=0.9,
                zorder=6,
            )
            handles.append(Line2D([], [], color=c, lw=1.2, label=f"target {i}"))
        handles += [
            Line2D([], [], ls="", marker="x", color="k", label="target start"),
            Line2D([], [], ls="", marker="o", color="w", mec="k", label="target end"),
            Line2D([], [], ls="", marker="D", color="w", mec="k", label="final estimate"),
        ]
    if city is None:
        handles.append(Line2D([], [], ls="", label="(map not available: no buildings)"))
    else:
        handles.append(plt.Rectangle((0, 0), 1, 1, fc=BUILDING_COLOR, ec="0.6", label="buildings"))
    ax.legend(handles=handles, fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(_title(run), fontsize=9)
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.grid(alpha=0.25)
    return fig


def psnr_figure(run: Run):
    """PSNR of the NeRF belief per planning step (``belief_psnr*`` columns)."""
    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    m = run.metrics
    for k, column in enumerate(run.psnr_columns()):
        rows = m[m[column].notna()]
        ax.plot(
            rows["planning_step"],
            rows[column],
            marker="o",
            ms=3,
            lw=1.4,
            color=plt.get_cmap("Dark2")(k),
            label=column.removeprefix("belief_"),
        )
    ax.legend(fontsize=8)
    ax.set_title(f"NeRF reconstruction · {_title(run)}", fontsize=9)
    ax.set_xlabel("planning step")
    ax.set_ylabel("PSNR (dB)")
    ax.grid(alpha=0.3)
    return fig


def varied_figure(table: pd.DataFrame, x: str, others: list[str]):
    """TE mean against the varied field ``x`` (e.g. ``scouts``), one panel per map, one
    line per method, target policy and value of the ``others`` varied fields (e.g.
    ``joint``); points at the mean over seeds, error bars one std (report.table's
    ``varied_table``)."""
    maps = sorted(table["map"].unique())
    lines = ["method", "target_policy", *others]
    cmap = plt.get_cmap("tab10")
    labels = sorted({_line_label(r, lines) for _, r in table.iterrows()})
    # one legend for all panels, below them: inside a panel it hides the points
    panel_in, legend_in = 3.6, 0.2 * -(-len(labels) // 2) + 0.1  # two labels a row
    fig, axes = plt.subplots(1, len(maps), figsize=(4.8 * len(maps), panel_in + legend_in),
                             squeeze=False)
    for ax, map_name in zip(axes[0], maps, strict=True):
        for key, rows in table[table["map"] == map_name].groupby(lines, sort=True):
            rows = rows.sort_values(x)
            label = _line_label(dict(zip(lines, key, strict=True)), lines)
            ax.errorbar(rows[x], rows["te_mean_m"], yerr=rows["te_mean_std_m"], marker="o",
                        capsize=3, lw=1.6, color=cmap(labels.index(label) % 10), label=label)
        ax.set_title(f"{map_name}: TE mean against {x} (mean ± std over seeds)", fontsize=9)
        ax.set_xlabel(x)
        if pd.api.types.is_integer_dtype(table[x]):
            ax.set_xticks(sorted(table[x].unique()))
        ax.set_ylabel("TE mean (m)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    handles = {h.get_label(): h for ax in axes[0] for h in ax.get_legend_handles_labels()[0]}
    fig.legend([handles[label] for label in labels], labels, loc="lower center", ncol=2,
               fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, legend_in / (panel_in + legend_in), 1, 1))
    return fig


def _line_label(row, lines: list[str]) -> str:
    """``gt-mi, joint=greedy`` (the target policy only when it is not ``active``)."""
    parts = [str(row["method"])]
    if row["target_policy"] != "active":
        parts.append(f"{row['target_policy']} targets")
    parts += [f"{name}={row[name]}" for name in lines[2:]]
    return ", ".join(parts)


def comparison_figure(runs: list[Run], method_of=None):
    """Mean tracking error over targets per step, mean and ±1 std band over seeds, one
    panel per (map, target policy), one curve per method (``method_of(run)``, default
    ``run.method``; the report labels runs of different varied values apart)."""
    method_of = method_of or (lambda run: run.method)
    groups: dict[tuple[str, str], dict[str, list[Run]]] = {}
    for run in runs:
        groups.setdefault((run.map, run.target_policy), {}).setdefault(
            method_of(run), []).append(run)
    n = len(groups)
    fig, axes = plt.subplots(n, 1, figsize=(8.0, 3.4 * n), squeeze=False)
    cmap = plt.get_cmap("tab10")
    methods = sorted({method_of(r) for r in runs})
    for ax, ((map_name, target_policy), by_method) in zip(
        axes[:, 0], sorted(groups.items()), strict=True
    ):
        for method, members in sorted(by_method.items()):
            steps, mean, std = _over_seeds(members)
            c = cmap(methods.index(method) % 10)
            seeds = len({r.seed for r in members})
            ax.plot(
                steps,
                mean,
                color=c,
                lw=1.6,
                label=f"{method} ({seeds} seed{'s' if seeds != 1 else ''})",
            )
            ax.fill_between(steps, mean - std, mean + std, color=c, alpha=0.2, lw=0)
        survey = max(r.survey_steps for m in by_method.values() for r in m)
        if survey:
            ax.axvspan(-0.5, survey - 0.5, color="0.93", zorder=0, lw=0)
        ax.set_title(
            f"{map_name} · {target_policy} targets: mean TE over targets (mean ± std over seeds)",
            fontsize=9,
        )
        ax.set_xlabel("control step")
        ax.set_ylabel("mean tracking error (m)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def psnr_comparison_figure(runs: list[Run]):
    """The paper's Figure 7 over runs: PSNR of the NeRF on its 20 most recent images
    after each planning step, mean and ±1 std band over seeds, one panel per map, one
    curve per method. None when no run has a NeRF."""
    nerf_runs = [r for r in runs if "belief_psnr_db" in r.psnr_columns()]
    if not nerf_runs:
        return None
    maps = sorted({r.map for r in nerf_runs})
    fig, axes = plt.subplots(len(maps), 1, figsize=(7.0, 3.2 * len(maps)), squeeze=False)
    cmap = plt.get_cmap("tab10")
    methods = sorted({r.method for r in nerf_runs})
    for ax, map_name in zip(axes[:, 0], maps, strict=True):
        for method in methods:
            members = [r for r in nerf_runs if r.map == map_name and r.method == method]
            if not members:
                continue
            table = pd.concat(
                [r.metrics.dropna(subset=["belief_psnr_db"]).set_index("planning_step")[
                    "belief_psnr_db"] for r in members], axis=1)
            mean, std = table.mean(axis=1), table.std(axis=1, ddof=0)
            c = cmap(methods.index(method) % 10)
            ax.plot(table.index, mean, color=c, lw=1.6, marker="o", ms=2.5,
                    label=f"{method} ({len(members)} run{'s' if len(members) != 1 else ''})")
            ax.fill_between(table.index, mean - std, mean + std, color=c, alpha=0.2, lw=0)
        ax.set_title(f"{map_name}: NeRF PSNR on the 20 most recent images "
                     "(mean ± std over seeds)", fontsize=9)
        ax.set_xlabel("planning step (0: the training after the survey)")
        ax.set_ylabel("PSNR (dB)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def _over_seeds(runs: list[Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step: mean and std over the runs that reached it (partial runs drop out)."""
    length = max(r.steps for r in runs)
    table = np.full((len(runs), length), np.nan)
    for k, run in enumerate(runs):
        if run.steps:
            table[k, : run.steps] = run.errors_m().mean(axis=1)
    # every step up to the longest run has at least that run's value
    return np.arange(length), np.nanmean(table, axis=0), np.nanstd(table, axis=0)
