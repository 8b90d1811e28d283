"""Report: recorded runs -> the paper's Table II and figures; a run -> the Rerun viewer.

Light to import: plotting (matplotlib) and Rerun load only in the modules that use them
(`report.plots`, `report.build`, `report.rerun_view`, `report.live`)."""

from activescout.report.runs import Run, find_runs, load_run, load_runs, method_label
from activescout.report.table import paper_table, runs_table, tracking_table, with_paper

__all__ = [
    "Run",
    "find_runs",
    "load_run",
    "load_runs",
    "method_label",
    "paper_table",
    "runs_table",
    "tracking_table",
    "with_paper",
]
