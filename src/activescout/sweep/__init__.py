"""Sweeps: a grid of episodes (maps x policies x target policies x seeds x varied fields),
one run folder each, resumable, on local processes or a Ray cluster.

`SweepSpec` (grid.py) describes the grid; `run_sweep` (driver.py) runs it through an
`Executor` (executors.py); `execute` (worker.py) is what runs inside a worker.
"""

from activescout.sweep.driver import (
    MANIFEST,
    SweepCounts,
    SweepResult,
    is_complete,
    prepare_maps,
    report_function,
    report_sweep,
    run_sweep,
    stop_on_sigterm,
)
from activescout.sweep.executors import (
    EXECUTORS,
    Executor,
    InlineExecutor,
    LocalExecutor,
    RayExecutor,
    make_executor,
)
from activescout.sweep.grid import (
    RunSpec,
    SweepSpec,
    identity_hash,
    load_sweep_file,
    make_run,
    parse_list,
    parse_sets,
)
from activescout.sweep.worker import RunJob, execute

__all__ = [
    "EXECUTORS",
    "MANIFEST",
    "Executor",
    "InlineExecutor",
    "LocalExecutor",
    "RayExecutor",
    "RunJob",
    "RunSpec",
    "SweepCounts",
    "SweepResult",
    "SweepSpec",
    "identity_hash",
    "execute",
    "is_complete",
    "load_sweep_file",
    "make_executor",
    "make_run",
    "parse_list",
    "parse_sets",
    "prepare_maps",
    "report_function",
    "report_sweep",
    "run_sweep",
    "stop_on_sigterm",
]
