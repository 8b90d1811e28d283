"""`activescout report` (Table II and figures from recorded runs) and `activescout view`
(a run in the Rerun viewer)."""

from __future__ import annotations

import os
from pathlib import Path

import typer
from rich.console import Console
from rich.markdown import Markdown

from activescout.cli.notes import default_note


def report(
    run_dirs: list[Path] = typer.Argument(
        ..., help="Run folders, or folders holding runs (searched recursively)."
    ),
    out: Path = typer.Option(
        None, "--out", help="Output folder. " + default_note("report/ inside the first RUN_DIR")
    ),
    compare_paper: bool = typer.Option(
        False, "--compare-paper", help="Add the paper's Table II numbers next to ours."
    ),
    plots: bool = typer.Option(
        True, "--plots/--no-plots", help="Per-run figures (the table and comparison always)."
    ),
    jobs: int = typer.Option(
        os.cpu_count() or 1, "--jobs", "-j", help="Processes drawing the per-run figures."
    ),
    estimator: str = typer.Option(
        "mean", help="Estimate whose TE the table gives: mean (the posterior mean, the "
        "paper's text), top500 (the mean of the 500 heaviest cells, the paper's code) or median "
        "(the spatial median, which minimises the expected distance)."
    ),
) -> None:
    """Table II (mean ± std over seeds per map, method, target policy) and the figures."""
    from activescout.report.build import write_report
    from activescout.report.runs import find_runs

    console = Console()
    err = Console(stderr=True)
    for folder in find_runs(run_dirs):
        recover_cut_logs(folder, err)
    result = write_report(
        run_dirs, out, compare_paper=compare_paper, plots_per_run=plots, jobs=jobs,
        estimator=estimator,
    )
    for warning in result.warnings:
        err.print(f"[yellow]warning:[/] {warning}", highlight=False)
    console.print(Markdown(result.markdown))
    console.print(
        f"{len(result.runs)} runs; {len(result.files)} files written to {result.out_dir}",
        highlight=False,
    )


def view(
    run_dir: Path = typer.Argument(..., help="A run folder (with episode.mcap)."),
    save: Path = typer.Option(
        None, "--save", help="Write the recording to this .rrd file instead of opening a viewer."
    ),
    web: bool = typer.Option(
        False, "--web", help="Serve the web viewer (for machines without a native GL viewer)."
    ),
    port: int = typer.Option(9090, help="Web viewer port (with --web)."),
) -> None:
    """Open a run in the Rerun viewer: camera, depth, 3-D scene with the city mesh and the
    filters, the tracking-error plot. A log cut off by a hard kill is rebuilt first (as
    `activescout recover` does)."""
    from activescout.report.rerun_view import open_in_viewer, save_rrd

    if run_dir.is_dir():  # a missing folder: save_rrd says so
        recover_cut_logs(run_dir, Console(stderr=True))
    if save:
        path = save_rrd(run_dir, save)
        typer.echo(str(path))
        return
    open_in_viewer(run_dir, web=web, web_port=port)


def recover_cut_logs(run_dir: Path, err: Console) -> None:
    """Rebuild the logs a hard kill cut off (``activescout recover``), one line each; a
    log that cannot be rebuilt is a warning: the tables and Rerun's streaming import
    still read it up to the cut."""
    from activescout.errors import UserError
    from activescout.recording.recover import cut_logs, recover_log

    for log in cut_logs(run_dir):
        try:
            recovery = recover_log(log)
        except UserError as exc:
            err.print(f"[yellow]warning:[/] {exc}", highlight=False, soft_wrap=True)
            continue
        if recovery is not None:
            err.print(recovery.describe(), highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("report")(report)
    app.command("view")(view)
