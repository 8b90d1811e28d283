"""`write_report`: runs -> Table II (Markdown, CSV, LaTeX) and the figures, in one folder.

Layout of the output folder::

    table.md  table.csv  table.tex      Table II (with the paper's numbers: --compare-paper)
    runs.csv                            one row per run (status, steps, TE, varied fields)
    varied.md  varied.csv               runs that differ in other config fields (a sweep's
                                        --vary): TE mean +- std over seeds against them
    te_vs_FIELD.png/.pdf                TE mean against the varied numeric field (scouts
                                        first), one panel per map
    comparison.png/.pdf                 policies over steps, mean and band over seeds
    psnr.png/.pdf                       NeRF PSNR per planning step (Figure 7), NeRF runs only
    runs/NAME/tracking_error.png/.pdf   Figure 5 style
    runs/NAME/trajectory.png/.pdf       footprints, scout and target paths, estimates
    runs/NAME/psnr.png/.pdf             NeRF runs only
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from activescout.report import plots
from activescout.report.runs import Run, load_runs
from activescout.report.table import (
    check_estimator,
    config_value,
    runs_table,
    to_latex,
    to_markdown,
    tracking_table,
    varied_fields,
    varied_label,
    varied_markdown,
    varied_table,
    with_paper,
    with_varied_methods,
)

CityLoader = Callable[[str], object]


@dataclass
class Report:
    out_dir: Path
    runs: list[Run]
    per_run: pd.DataFrame
    table: pd.DataFrame
    markdown: str
    files: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def default_out_dir(paths: list[Path]) -> Path:
    """``report/`` inside the first path given (a run folder or a folder of runs)."""
    return Path(paths[0]) / "report"


def write_report(
    paths: list[Path],
    out_dir: Path | None = None,
    compare_paper: bool = False,
    plots_per_run: bool = True,
    city_loader: CityLoader | None = None,
    jobs: int = 1,
    estimator: str = "mean",
) -> Report:
    """Read the runs at or below ``paths`` and write the report into ``out_dir``.

    ``jobs`` > 1 draws the per-run figures in that many forked processes (matplotlib is
    single-threaded; the figures are independent). ``estimator``: whose TE the tables
    give (``report.table``)."""
    check_estimator(estimator)
    runs = load_runs(paths)
    out = Path(out_dir) if out_dir else default_out_dir(paths)
    out.mkdir(parents=True, exist_ok=True)
    warnings = [w for run in runs for w in run.warnings]
    varied = varied_fields(runs)
    per_run = runs_table(runs, estimator, varied)
    table = tracking_table(with_varied_methods(per_run, varied))
    if compare_paper:
        table = with_paper(table)
    markdown = to_markdown(table)
    files = [out / "table.md", out / "table.csv", out / "table.tex", out / "runs.csv"]
    files[0].write_text(markdown)
    table.to_csv(files[1], index=False, float_format="%.6g")
    files[2].write_text(to_latex(table))
    per_run.to_csv(files[3], index=False, float_format="%.6g")
    if varied:
        extra, markdown_varied = _varied_files(per_run, varied, out)
        files += extra
        markdown += f"\nTE against {', '.join(varied)}:\n\n{markdown_varied}"

    def method_of(run: Run) -> str:
        return varied_label(run.method, {k: config_value(run, k) for k in varied})

    files += plots.save(plots.comparison_figure(runs, method_of), out / "comparison")
    psnr = plots.psnr_comparison_figure(runs)
    if psnr is not None:
        files += plots.save(psnr, out / "psnr")
    if plots_per_run:
        cities = _CityCache(city_loader or _load_built_city, warnings)
        for run in runs:  # load each map once, before any worker starts
            cities.get(run.map)
        files += _all_run_figures(runs, out / "runs", cities.cities, jobs)
    return Report(out, runs, per_run, table, markdown, files, warnings)


def _varied_files(per_run: pd.DataFrame, varied: list[str], out: Path) -> tuple[list, str]:
    """varied.md / varied.csv, and te_vs_FIELD.png/.pdf against the first numeric varied
    field (``scouts`` when it is one of them); the Markdown table."""
    table = varied_table(per_run, varied)
    markdown = varied_markdown(table, varied)
    files = [out / "varied.md", out / "varied.csv"]
    files[0].write_text(markdown)
    table.to_csv(files[1], index=False, float_format="%.6g")
    numeric = [n for n in varied if pd.api.types.is_numeric_dtype(table[n])
               and not pd.api.types.is_bool_dtype(table[n])]
    if len(table) and numeric:
        x = "scouts" if "scouts" in numeric else numeric[0]
        others = [n for n in varied if n != x]
        files += plots.save(plots.varied_figure(table, x, others), out / f"te_vs_{x}")
    return files, markdown


_CITIES: dict[str, object] = {}  # the maps, inherited by forked workers (not pickled)


def _all_run_figures(runs: list[Run], root: Path, cities: dict, jobs: int) -> list[Path]:
    global _CITIES
    _CITIES = cities
    # a run with no complete step has nothing to draw (its warning says so)
    tasks = [(run, root / _unique_name(run, runs)) for run in runs if run.steps]
    if jobs <= 1 or len(tasks) <= 1:
        return [f for task in tasks for f in _run_figures(task)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=context) as pool:
        return [f for files in pool.map(_run_figures, tasks) for f in files]


def _run_figures(task: tuple[Run, Path]) -> list[Path]:
    run, folder = task
    files = plots.save(plots.tracking_error_figure(run), folder / "tracking_error")
    city = _CITIES.get(run.map)
    files += plots.save(plots.trajectory_figure(run, city), folder / "trajectory")
    if run.psnr_columns():
        files += plots.save(plots.psnr_figure(run), folder / "psnr")
    return files


def _unique_name(run: Run, runs: list[Run]) -> str:
    same = [r for r in runs if r.name == run.name]
    if len(same) == 1:
        return run.name
    return f"{run.path.parent.name}-{run.name}"


class _CityCache:
    """Each map loaded once per report; a map that cannot be loaded is warned about once
    and plotted without buildings."""

    def __init__(self, loader: CityLoader, warnings: list[str]) -> None:
        self.loader, self.warnings = loader, warnings
        self.cities: dict[str, object] = {}

    def get(self, name: str):
        if name not in self.cities:
            try:
                self.cities[name] = self.loader(name)
            except Exception as exc:  # any failure: plot without buildings, say why
                self.warnings.append(
                    f"map {name!r} not available ({exc}); trajectory plots have no buildings"
                )
                self.cities[name] = None
        return self.cities[name]


def _load_built_city(name: str):
    """A map already built under maps/ (a report never starts a map build)."""
    from activescout.maps.store import built_maps, load_city

    if name not in built_maps():
        raise KeyError(f"not built; `activescout fetch-map {name}` builds it")
    return load_city(name)
