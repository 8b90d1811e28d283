"""`run_sweep`: every run of a grid into its own folder under one output folder,
resumable, with a ``sweep.json`` manifest kept up to date as runs finish.

A run is done when its folder has ``summary.json`` with status ``complete`` and a
``config.json`` whose config hashes to the run's hash; such runs are skipped. Any other
folder of a planned run (failed, interrupted, killed hard, or a different config under
the same name) is replaced by a fresh run.
"""

from __future__ import annotations

import json
import shutil
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from activescout.recording import run_folder as rf
from activescout.sweep.executors import Executor
from activescout.sweep.grid import RunSpec, SweepSpec, identity_hash, recorded_identity
from activescout.sweep.worker import RunJob, record_outcome, summary_labels

MANIFEST = "sweep.json"
REPORT_DIR = "report"
WAIT_S = 0.5
MANIFEST_VERSION = 1


@dataclass
class SweepCounts:
    total: int
    skipped: int = 0  # complete from an earlier sweep
    done: int = 0  # completed now
    running: int = 0
    failed: int = 0
    interrupted: int = 0

    @property
    def finished(self) -> int:
        return self.skipped + self.done + self.failed + self.interrupted


@dataclass
class SweepResult:
    out_dir: Path
    counts: SweepCounts
    runs: list[RunSpec] = field(default_factory=list)
    summaries: dict[str, dict] = field(default_factory=dict)  # run name -> summary
    wall_s: float = 0.0

    @property
    def run_dirs(self) -> list[Path]:
        return [self.out_dir / run.name for run in self.runs]

    @property
    def failed(self) -> list[str]:
        return [n for n, s in self.summaries.items() if s.get("status") == "failed"]


def is_complete(run_dir: Path, expected_hash: str) -> bool:
    """The run folder holds a complete run of exactly this config."""
    try:
        summary = json.loads((run_dir / rf.SUMMARY).read_text())
        identity = recorded_identity(json.loads((run_dir / rf.CONFIG).read_text()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False
    return summary.get("status") == "complete" and identity_hash(identity) == expected_hash


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    executor: Executor,
    runs: list[RunSpec] | None = None,
    on_update: Callable[[SweepCounts], None] | None = None,
) -> SweepResult:
    """Run every run of ``spec`` not already complete in ``out_dir``.

    ``runs``: the checked expansion of ``spec`` (pass it when already made, e.g. by the
    CLI while validating). Ctrl-C stops the running jobs (each records
    ``interrupted``), updates the manifest and re-raises.
    """
    started = time.perf_counter()
    runs = runs if runs is not None else spec.runs()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    counts = SweepCounts(total=len(runs))
    result = SweepResult(out_dir, counts, runs)
    manifest = _Manifest(out_dir, spec, runs, executor)
    queue: deque[RunSpec] = deque()
    for run in runs:
        run_dir = out_dir / run.name
        if is_complete(run_dir, run.config_hash):
            counts.skipped += 1
            result.summaries[run.name] = manifest.finish(run.name, _read_summary(run_dir),
                                                         resumed=True)
        else:
            queue.append(run)
    manifest.write()
    _notify(on_update, counts)

    in_flight: dict[Future, RunSpec] = {}
    try:
        while queue or in_flight:
            if queue and len(in_flight) < executor.slots:
                while queue and len(in_flight) < executor.slots:
                    run = queue.popleft()
                    _clear(out_dir / run.name)
                    in_flight[executor.submit(_job(run, out_dir))] = run
                    manifest.start(run.name)
                counts.running = len(in_flight)
                manifest.write()
                _notify(on_update, counts)
            # short waits: a Ctrl-C delivered to another thread (Ray's) only runs its
            # Python handler once the main thread is back in the interpreter
            done, _ = wait(in_flight, timeout=WAIT_S, return_when=FIRST_COMPLETED)
            for future in done:
                _record(result, manifest, executor, in_flight.pop(future), future)
            if done:
                counts.running = len(in_flight)
                manifest.write()
                _notify(on_update, counts)
    except KeyboardInterrupt:
        executor.interrupt()
        done, _ = wait(in_flight, timeout=60)
        for future in done:
            _record(result, manifest, executor, in_flight.pop(future), future)
        _settle_unrecorded(result, manifest, {run.name for run in in_flight.values()})
        counts.running = len(in_flight)
        manifest.write(interrupted=True)
        raise
    finally:
        result.wall_s = time.perf_counter() - started
        manifest.data["wall_s"] = result.wall_s
        manifest.write(interrupted=bool(in_flight or queue))
    counts.running = 0
    _notify(on_update, counts)
    return result


@contextmanager
def stop_on_sigterm():
    """Within: SIGTERM (a scheduler's or `kill`'s stop) stops the sweep as Ctrl-C does."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _job(run: RunSpec, out_dir: Path) -> RunJob:
    return RunJob(run.name, run.config.to_dict(), str(out_dir / run.name))


def _clear(run_dir: Path) -> None:
    """A planned run's folder that is not complete is replaced, never mixed with."""
    if run_dir.exists():
        shutil.rmtree(run_dir)


def _record(result: SweepResult, manifest: _Manifest, executor: Executor, run: RunSpec,
            future: Future) -> None:
    try:
        summary = future.result()
    except BaseException as exc:  # worker died hard, Ray task cancelled, ...
        explain = getattr(executor, "explain", None)
        why = explain(exc) if explain else ""
        summary = _failed_in_parent(result.out_dir / run.name, run, exc, why)
    _count(result.counts, summary.get("status"))
    result.summaries[run.name] = manifest.finish(run.name, summary)


def _settle_unrecorded(result: SweepResult, manifest: _Manifest,
                       still_running: set[str]) -> None:
    """Runs the manifest calls running that no future stands for any more: the Ctrl-C
    landed between a job's end and its record. Their folders say what happened."""
    for run in result.runs:
        if manifest.data["runs"][run.name]["status"] != "running" or run.name in still_running:
            continue
        summary = record_outcome(result.out_dir / run.name, summary_labels(run.to_dict()),
                                 "interrupted")
        _count(result.counts, summary.get("status"))
        result.summaries[run.name] = manifest.finish(run.name, summary)


def _count(counts: SweepCounts, status: str | None) -> None:
    if status == "complete":
        counts.done += 1
    elif status == "interrupted":
        counts.interrupted += 1
    else:
        counts.failed += 1


def _failed_in_parent(run_dir: Path, run: RunSpec, exc: BaseException, why: str = "") -> dict:
    """The worker could not say what happened (it died, or Ray cancelled the task)."""
    cancelled = "Cancel" in type(exc).__name__ or isinstance(exc, KeyboardInterrupt)
    labels = summary_labels(run.to_dict())
    if cancelled:
        return record_outcome(run_dir, labels, "interrupted")
    error = f"{type(exc).__name__}: {exc}" + (f" ({why})" if why else "")
    return record_outcome(run_dir, labels, "failed", error)


def _read_summary(run_dir: Path) -> dict:
    return json.loads((run_dir / rf.SUMMARY).read_text())


def _notify(on_update: Callable[[SweepCounts], None] | None, counts: SweepCounts) -> None:
    if on_update:
        on_update(counts)


class _Manifest:
    """``sweep.json``: the grid, the executor, and one entry per run (status, TE, error)."""

    def __init__(self, out_dir: Path, spec: SweepSpec, runs: list[RunSpec],
                 executor: Executor) -> None:
        self.path = out_dir / MANIFEST
        self.data = {
            "version": MANIFEST_VERSION,
            "started": datetime.now().isoformat(timespec="seconds"),
            "grid": spec.to_dict(),
            "executor": {"name": executor.name, "slots": executor.slots,
                         "threads_per_run": getattr(executor, "threads", None)},
            "status": "running",
            "runs": {run.name: {**run.to_dict(), "status": "pending"} for run in runs},
        }

    def start(self, name: str) -> None:
        self.data["runs"][name]["status"] = "running"

    def finish(self, name: str, summary: dict, resumed: bool = False) -> dict:
        entry = self.data["runs"][name]
        entry["status"] = summary.get("status", "failed")
        entry["resumed"] = resumed
        for key in ("wall_s", "steps", "te_mean_m", "te_min_m", "te_max_m", "error"):
            if key in summary:
                entry[key] = summary[key]
            else:
                entry.pop(key, None)
        return summary

    def write(self, interrupted: bool = False) -> None:
        statuses = {r["status"] for r in self.data["runs"].values()}
        if interrupted:
            self.data["status"] = "interrupted"
        elif statuses & {"pending", "running"}:
            self.data["status"] = "running"
        else:  # every run has an outcome: the sweep is complete or it is not
            self.data["status"] = "complete" if statuses <= {"complete"} else "incomplete"
        self.data["updated"] = datetime.now().isoformat(timespec="seconds")
        rf.write_json(self.path, self.data)


def prepare_maps(names: tuple[str, ...], log: Callable[[str], None] | None = None) -> None:
    """Build the bundled maps the sweep names that are not built yet (or whose cache is
    of another version), once, here: the workers only load them (building the same map
    in several workers at once would repeat the work and race on its folder)."""
    from activescout.maps.store import built_maps, load_city, needs_build

    missing = [name for name in names if name not in built_maps() or needs_build(name)]
    for name in missing:
        if log:
            log(f"building map {name} (once) ...")
        load_city(name)


def report_sweep(result: SweepResult):
    """`activescout report` on the complete runs of this sweep (not on stray folders in
    its output folder), into ``OUT/report/``; None when no run is complete.

    REPORT HOOK: `activescout.report` is being built alongside this package; while it
    is missing the sweep ends without a report (and tests/test_sweep.py skips its check).
    """
    write_report = report_function()
    if write_report is None:
        return None
    # complete runs only: a failed run's partial steps would skew Table II (the sweep
    # lists the failures itself)
    folders = [result.out_dir / name for name, s in result.summaries.items()
               if s.get("status") == "complete"]
    if not folders:
        return None
    return write_report(folders, out_dir=result.out_dir / REPORT_DIR)


def report_function():
    """`activescout.report`'s entry point, or None while that package is not there."""
    try:
        from activescout import report
    except ImportError:
        return None
    if hasattr(report, "write_report"):
        return report.write_report
    try:
        from activescout.report.build import write_report
    except ImportError:
        return None
    return write_report
