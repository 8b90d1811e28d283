"""What runs inside a worker (a local process or a Ray task): one run, never raising.

A `RunJob` is plain data (a config dict, a folder, a thread count) so it pickles to any
executor. `execute` turns every outcome into a summary dict: the runner's own summary
when it got that far, else a ``failed`` summary it writes itself, so every run of a
sweep ends with a ``summary.json`` saying what happened (only a hard kill leaves none).
"""

from __future__ import annotations

import json
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from activescout.recording import run_folder as rf

Runner = Callable[..., dict]  # (EpisodeConfig, run_dir: Path) -> summary
ERROR_FILE = "error.txt"
# Thread pools a run can start: BLAS/OpenMP (numpy, torch) and Mesa's llvmpipe renderer.
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "LP_NUM_THREADS")


@dataclass(frozen=True)
class RunJob:
    name: str
    config: dict  # EpisodeConfig.to_dict()
    run_dir: str
    threads: int = 0  # torch threads in the worker; 0 = leave as is


def thread_env(threads: int) -> dict[str, str]:
    """Environment that caps every thread pool of a worker at ``threads``."""
    return {name: str(threads) for name in THREAD_ENV}


def episode_runner(config, run_dir: Path) -> dict:
    """The real runner: one episode, replacing whatever is in ``run_dir``."""
    from activescout.episode.runner import run_episode  # heavy (renderer, torch)

    return run_episode(config, run_dir, force=True)


def execute(job: RunJob, runner: Runner | None = None) -> dict:
    """Run one job; return its summary (status complete / failed / interrupted)."""
    from activescout.episode.config import EpisodeConfig

    global _running, _stop_requested
    _stop_requested = False
    set_torch_threads(job.threads)
    run_dir = Path(job.run_dir)
    try:
        _running = True
        try:
            return (runner or episode_runner)(EpisodeConfig(**job.config), run_dir)
        finally:
            _running = False
    except KeyboardInterrupt:
        return _recorded(job, run_dir, "interrupted")
    except Exception as exc:  # a failing run is recorded and must not stop the others
        if _stop_requested:  # the interrupt surfaced as another error (e.g. inside ctypes)
            return _recorded(job, run_dir, "interrupted")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / ERROR_FILE).write_text(traceback.format_exc())
        return _recorded(job, run_dir, "failed", f"{type(exc).__name__}: {exc}")


def request_stop(signum=None, frame=None) -> None:
    """SIGTERM handler of the local workers: stop the running episode as Ctrl-C would.
    Between runs it does nothing (the pool's shutdown ends an idle worker), so a stop
    never lands in the pool's own code sending a result back."""
    global _stop_requested
    if _running:
        _stop_requested = True
        raise KeyboardInterrupt


_running = False
_stop_requested = False


def set_torch_threads(threads: int) -> None:
    """Cap torch's pool. The executors also put `thread_env` into the environment the
    worker starts with (BLAS and llvmpipe read it once, at load; torch reads it when it
    is first imported), so a torch that is not loaded yet needs nothing here."""
    if threads > 0 and "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _recorded(job: RunJob, run_dir: Path, status: str, error: str = "") -> dict:
    return record_outcome(run_dir, summary_labels(job.config), status, error)


def summary_labels(config: dict) -> dict:
    """What a summary written without the runner says the run was."""
    return {k: config[k] for k in ("map", "policy", "target_policy", "seed")}


def record_outcome(run_dir: Path, labels: dict, status: str, error: str = "") -> dict:
    """Write ``status`` into the run's summary: the runner's own (steps, TE so far) when
    it got as far as writing one, else a new one from ``labels`` (map, policy, ...)."""
    path = run_dir / rf.SUMMARY
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        summary = {"steps": 0, "wall_s": 0.0, **labels}
    if summary.get("status") == "complete":
        return summary  # the run got to its end before the stop or the crash: it stands
    summary["status"] = status
    if error:
        summary["error"] = error
    elif status == "interrupted":
        summary.pop("error", None)  # what the interrupt looked like on its way out
    run_dir.mkdir(parents=True, exist_ok=True)
    rf.write_json(path, summary)
    return summary
