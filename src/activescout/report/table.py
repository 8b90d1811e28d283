"""The paper's Table II from runs: one row per (map, method, target policy), TE mean /
min / max as mean +- std over the seeds present, and the number of seeds.

The TE of a table is that of one estimator, named in its ``estimator`` column: ``mean``
(default: the posterior mean, which the paper's text reports and which minimises the
expected squared error under the filter) or ``top500`` (the weighted mean of the 500
heaviest cells, which the paper's reference code reports). The per-run table also gives
the TE mean of every estimator (``{name}_te_mean_m``).

The standard deviation is the population one (``ddof=0``, numpy's default), so a single
seed has std 0 rather than NaN; with the paper's 3 seeds the sample std is sqrt(3/2)
times larger.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd

from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError
from activescout.recording.metrics import all_found_step
from activescout.report.runs import Run, paper_method
from activescout.tracking import ESTIMATORS  # runs record error_{name}_m_{i} of each

KEYS = ["map", "method", "target_policy"]
MEASURES = ["te_mean_m", "te_min_m", "te_max_m"]
HEADERS = {"te_mean_m": "TE mean (m)", "te_min_m": "TE min (m)", "te_max_m": "TE max (m)"}
PAPER_FILE = Path(__file__).resolve().parents[1] / "data" / "paper_table2.csv"


def check_estimator(estimator: str) -> str:
    if estimator not in ESTIMATORS:
        raise UserError(
            f"unknown estimator {estimator!r}; choose one of {', '.join(ESTIMATORS)}"
        )
    return estimator


def runs_table(runs: list[Run], estimator: str = "mean",
               varied: list[str] | None = None) -> pd.DataFrame:
    """One row per run: what it was, how far it got, its TE by ``estimator`` (and the TE
    mean of every estimator), and its value of each ``varied`` field
    (:func:`varied_fields`)."""
    check_estimator(estimator)
    rows = []
    for run in runs:
        rows.append(
            {
                "map": run.map,
                "method": run.method,
                "policy": run.policy,
                "target_policy": run.target_policy,
                "seed": run.seed,
                **{name: config_value(run, name) for name in varied or []},
                "status": run.status,
                "steps": run.steps,
                "planned_steps": (run.summary or {}).get("planned_steps", np.nan),
                "targets": run.n_targets,
                "estimator": estimator,
                **run.tracking_error(estimator),
                **{f"{name}_te_mean_m": run.tracking_error(name)["te_mean_m"]
                   for name in ESTIMATORS},
                "psnr_mean_db": run.psnr_mean_db(),
                "paper_method": paper_method(run.config),
                "all_found_step_20m": (
                    all_found_step(run.errors_m(estimator))
                    if run.steps and run.n_targets else None
                ),
                "run": str(run.path),
            }
        )
    return pd.DataFrame(rows)


def tracking_table(per_run: pd.DataFrame, by: list[str] | None = None) -> pd.DataFrame:
    """Table II: mean and std over seeds of each TE measure, per (map, method, targets)
    and value of each field in ``by`` (population std). A run with no complete step has
    no TE and counts as no seed."""
    keys = [*KEYS, *(by or [])]
    per_run = per_run[per_run["te_mean_m"].notna()] if "te_mean_m" in per_run else per_run
    if per_run.empty:
        return pd.DataFrame(columns=[*keys, "estimator", "seeds", "paper_method"])
    grouped = per_run.groupby(keys, sort=True, dropna=False)
    out = grouped[MEASURES].agg(["mean", lambda v: float(np.std(v.to_numpy()))])
    out.columns = [m if stat == "mean" else f"{m[:-2]}_std_m" for m, stat in out.columns]
    out["seeds"] = grouped["seed"].nunique()
    out["seed_list"] = grouped["seed"].agg(lambda s: " ".join(str(v) for v in sorted(set(s))))
    out["estimator"] = grouped["estimator"].first() if "estimator" in per_run else "mean"
    # one value per row: the method label fixes the policy, the training and the profile
    out["paper_method"] = grouped["paper_method"].first() if "paper_method" in per_run else None
    out = out.reset_index()
    return out[[*keys, "estimator", "seeds", *_measure_columns(), "seed_list", "paper_method"]]


#: Fields that are the sweep's own axes (Table II's keys and the seeds), never "varied".
AXIS_FIELDS = ("map", "policy", "target_policy", "seed")
_DEFAULTS = {f.name: f.default for f in fields(EpisodeConfig)}


def config_value(run: Run, name: str):
    """The run's value of config field ``name`` (the default where its config.json,
    recorded before the field existed, has none)."""
    return run.config.get(name, _DEFAULTS.get(name))


def varied_fields(runs: list[Run]) -> list[str]:
    """The config fields (besides map, policy, target policy and seed) on which runs of
    one Table II row (map, method, target policy) differ: a sweep's ``--vary`` /
    ``[vary]`` axes, or runs of different settings put together. A field that differs
    only between rows (a NeRF run's training steps against a known-map run's 0) is no
    varied field. With ``scouts`` also ``joint`` (how several scouts planned), and
    ``scouts`` last, so a table reads map, method, joint, K."""
    rows: dict[tuple, list[Run]] = {}
    for run in runs:
        rows.setdefault((run.map, run.method, run.target_policy), []).append(run)
    names = [n for n in _DEFAULTS if n not in AXIS_FIELDS
             and any(len({repr(config_value(r, n)) for r in row}) > 1
                     for row in rows.values())]
    if "scouts" in names and "joint" not in names:
        names.append("joint")
    return sorted(names, key=lambda n: (n == "scouts", n))


def varied_label(method: str, values: dict) -> str:
    """``gt-mi [joint=greedy scouts=2]``: a method label that keeps runs of different
    varied values apart in Table II and the comparison figure."""
    if not values:
        return method
    return f"{method} [{' '.join(f'{k}={v}' for k, v in values.items())}]"


def with_varied_methods(per_run: pd.DataFrame, varied: list[str]) -> pd.DataFrame:
    """The per-run table with each method labelled by its varied values
    (:func:`varied_label`), so that Table II never pools them."""
    if not varied:
        return per_run
    out = per_run.copy()
    out["method"] = [varied_label(m, {k: r[k] for k in varied})
                     for m, (_, r) in zip(per_run["method"], per_run.iterrows(), strict=True)]
    return out


def varied_table(per_run: pd.DataFrame, varied: list[str]) -> pd.DataFrame:
    """TE against the varied fields: one row per (map, method, target policy, value of
    each varied field), TE mean as mean and std over the seeds (:func:`tracking_table`
    by those fields), the seed count and list. Runs with no TE count as no seed."""
    return tracking_table(per_run, by=varied).reindex(
        columns=[*KEYS, *varied, "seeds", "te_mean_m", "te_mean_std_m", "seed_list"])


def varied_markdown(table: pd.DataFrame, varied: list[str]) -> str:
    """The varied table as Markdown: TE mean ``mean ± std`` (m) over the seeds."""
    headers = ["Map", "Method", "Targets", *varied, "Seeds", "TE mean (m)"]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(headers)) + "|"]
    for _, r in table.iterrows():
        cells = [str(r["map"]), str(r["method"]), str(r["target_policy"]),
                 *(str(r[name]) for name in varied), str(int(r["seeds"])),
                 _cell(r["te_mean_m"], r["te_mean_std_m"], " ± ")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paper_table() -> pd.DataFrame:
    """The paper's Table II (src/activescout/data/paper_table2.csv, with its source)."""
    return pd.read_csv(PAPER_FILE, comment="#")


def with_paper(table: pd.DataFrame, paper: pd.DataFrame | None = None) -> pd.DataFrame:
    """Our rows next to the paper's (``paper_*`` columns), paired by the paper's method
    each row stands for (``paper_method``: a cpu-fast nerf-mi beside NeRF:4k+MI; see
    ``runs.paper_method``); the paper's rows for the maps we ran that no row of ours
    stands for are kept, under the paper's method label, with our columns empty."""
    paper = paper_table() if paper is None else paper
    paper = paper[paper["map"].isin(table["map"])] if len(table) else paper
    measures = ["seeds", *_measure_columns()]
    renamed = paper[["map", "target_policy", "paper_method", "method", *measures]].rename(
        columns={"method": "paper_label", **{c: f"paper_{c}" for c in measures}}
    )
    if "paper_method" not in table:  # a table made by hand: pair our labels with the CSV's
        table = table.assign(paper_method=table["method"].map(
            dict(zip(paper["method"], paper["paper_method"], strict=True))))
    merged = table.merge(renamed, on=["map", "target_policy", "paper_method"], how="outer")
    merged["method"] = merged["method"].fillna(merged["paper_label"])
    return merged.drop(columns="paper_label").sort_values(KEYS, ignore_index=True)


def _measure_columns() -> list[str]:
    return [c for m in MEASURES for c in (m, f"{m[:-2]}_std_m")]


# -- formats ------------------------------------------------------------------------------
def _cell(mean: float, std: float, sep: str) -> str:
    if pd.isna(mean):
        return "-"
    return f"{mean:.3f}{sep}{std:.3f}"


def _display_rows(table: pd.DataFrame, sep: str) -> tuple[list[str], list[list[str]]]:
    compare = "paper_te_mean_m" in table.columns
    headers = ["Map", "Method", "Targets", "Estimator", "Seeds", *HEADERS.values()]
    if compare:
        headers += ["Paper method", *(f"paper {h}" for h in HEADERS.values())]
    rows = []
    for _, r in table.iterrows():
        seeds = "-" if pd.isna(r.get("seeds")) else str(int(r["seeds"]))
        estimator = "-" if pd.isna(r.get("estimator")) else str(r["estimator"])
        row = [str(r["map"]), str(r["method"]), str(r["target_policy"]), estimator, seeds]
        row += [_cell(r[m], r[f"{m[:-2]}_std_m"], sep) for m in MEASURES]
        if compare:
            row.append("-" if pd.isna(r.get("paper_method")) else str(r["paper_method"]))
            row += [_cell(r[f"paper_{m}"], r[f"paper_{m[:-2]}_std_m"], sep) for m in MEASURES]
        rows.append(row)
    return headers, rows


def to_markdown(table: pd.DataFrame) -> str:
    headers, rows = _display_rows(table, " ± ")
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(["---"] * len(headers)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def to_latex(table: pd.DataFrame) -> str:
    """A booktabs tabular in the paper's layout (needs ``\\usepackage{booktabs}``)."""
    headers, rows = _display_rows(table, r" $\pm$ ")
    align = "l l l l r " + " ".join(["r"] * (len(headers) - 5))
    out = [rf"\begin{{tabular}}{{{align}}}", r"\toprule", " & ".join(headers) + r" \\"]
    out.append(r"\midrule")
    previous_map = None
    for row in rows:
        if previous_map is not None and row[0] != previous_map:
            out.append(r"\midrule")
        previous_map = row[0]
        out.append(" & ".join(_latex_escape(c) for c in row) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(out) + "\n"


def _latex_escape(text: str) -> str:
    if "$" in text:  # already LaTeX (the +- cells)
        return text
    return text.replace("_", r"\_").replace("&", r"\&").replace("%", r"\%")
