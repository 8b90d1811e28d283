"""Executors: where the runs of a sweep execute, behind one small interface.

An executor takes `RunJob`s and hands back `concurrent.futures.Future`s of their
summaries; ``slots`` says how many it runs at once (the sweep keeps that many in
flight, so "running" is exact and Ctrl-C has nothing queued to drain). ``interrupt``
asks the running jobs to stop (each records ``interrupted``); ``close`` frees it.

- `LocalExecutor`: worker processes on the local host (spawned, so each has its own
  renderer and torch), each capped at cores / workers threads.
- `RayExecutor`: Ray tasks on a local instance or an existing cluster (optional extra).
- `InlineExecutor`: in the calling process, one at a time (debugging, tests).
"""

from __future__ import annotations

import faulthandler
import multiprocessing
import multiprocessing.connection
import os
import signal
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Protocol

from activescout.errors import UserError
from activescout.maps.store import MAPS_ENV
from activescout.sweep.worker import RunJob, Runner, execute, request_stop, thread_env

EXECUTORS = ("local", "ray", "inline")


class Executor(Protocol):
    name: str
    slots: int

    def submit(self, job: RunJob) -> Future: ...

    def interrupt(self) -> None: ...

    def close(self) -> None: ...


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def make_executor(name: str, workers: int | None = None, ray_address: str | None = None,
                  runner: Runner | None = None) -> Executor:
    if name == "local":
        return LocalExecutor(workers, runner=runner)
    if name == "ray":
        return RayExecutor(address=ray_address, runner=runner)
    if name == "inline":
        return InlineExecutor(runner=runner)
    raise UserError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")


class InlineExecutor:
    """Runs each job when submitted, in this process (the future is already done)."""

    name = "inline"
    slots = 1

    def __init__(self, runner: Runner | None = None) -> None:
        self.runner = runner

    def submit(self, job: RunJob) -> Future:
        future: Future = Future()
        future.set_result(execute(job, self.runner))
        return future

    def interrupt(self) -> None:
        pass  # Ctrl-C reached the run itself, which recorded it

    def close(self) -> None:
        pass


class LocalExecutor:
    """A pool of spawned worker processes; each run gets cores // workers threads.

    The thread caps go into the environment the workers are spawned with (BLAS,
    OpenMP and llvmpipe read it once, at load) and into torch in each task. Workers
    ignore the terminal's Ctrl-C: the sweep decides, and stops them with SIGTERM,
    which each run turns into an ``interrupted`` summary.
    """

    name = "local"

    def __init__(self, workers: int | None = None, runner: Runner | None = None) -> None:
        cores = available_cores()
        self.slots = workers or cores
        if self.slots < 1:
            raise UserError(f"--workers must be at least 1, got {workers}")
        self.threads = max(1, cores // self.slots)
        self.runner = runner
        self._saved_env = _set_env(thread_env(self.threads))
        self._pool = self._new_pool()
        self._workers: dict = {}  # pid -> process, every worker this executor started
        self._explained: tuple = (None, "")

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            self.slots, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
        )

    def submit(self, job: RunJob) -> Future:
        job = RunJob(job.name, job.config, job.run_dir, self.threads)
        try:
            future = self._pool.submit(execute, job, self.runner)
        except BrokenProcessPool:  # a worker died hard (its runs are recorded failed)
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            future = self._pool.submit(execute, job, self.runner)
        self._workers.update(getattr(self._pool, "_processes", None) or {})
        return future

    def explain(self, exc: BaseException) -> str:
        """Why the pool broke: the workers that died, with their exit signal or code
        (SIGKILL is usually the out-of-memory killer, SIGSEGV a crash in native code)."""
        if not isinstance(exc, BrokenProcessPool):
            return ""
        if self._explained[0] is exc:  # one break fails every run in flight, same error
            return self._explained[1]
        died = []
        for pid, process in list(self._workers.items()):
            code = _exit_code(process)
            if code is None:
                continue
            del self._workers[pid]  # explained once
            if code not in (0, -signal.SIGTERM):  # SIGTERM: the pool stopping the others
                died.append(f"worker {pid} " + (f"killed by {signal.Signals(-code).name}"
                                                if code < 0 else f"exited with {code}"))
        self._explained = (exc, "; ".join(died))
        return self._explained[1]

    def interrupt(self) -> None:
        # private attribute, but the only handle on the worker pids; SIGTERM -> the
        # worker raises KeyboardInterrupt, so the running episode closes its log
        for process in list(getattr(self._pool, "_processes", {}).values()):
            if process.is_alive():
                os.kill(process.pid, signal.SIGTERM)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        _set_env(self._saved_env)


def _exit_code(process: multiprocessing.process.BaseProcess, timeout_s: float = 1.0
               ) -> int | None:
    """A worker's exit code, or None while it runs. The pool's own thread reaps dead
    workers too, and reaping and recording the code are two steps: a look in between
    finds neither (``waitpid`` says no such child, ``exitcode`` is still None), which
    under load left a hard death unexplained. So look again until the code is there."""
    process.join(timeout=timeout_s)
    ended = bool(multiprocessing.connection.wait([process.sentinel], timeout=0))
    deadline = time.monotonic() + timeout_s
    while ended and process.exitcode is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return process.exitcode


def _init_worker() -> None:
    faulthandler.enable()  # a crash in native code (renderer, torch) prints its stack
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, request_stop)


def _set_env(values: dict[str, str | None]) -> dict[str, str | None]:
    """Set (or, for None, remove) environment variables; return the previous values."""
    previous = {k: os.environ.get(k) for k in values}
    for key, value in values.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    return previous


class RayExecutor:
    """Ray tasks: a local instance (``address=None``) or a cluster (``"auto"``,
    ``"ray://head:10001"``, ``"head:6379"``). Each run reserves ``cpus_per_run`` CPUs
    and uses that many threads. Run folders are written by the workers, so on a
    cluster the output folder (and the maps folder) must be on a shared filesystem.
    """

    name = "ray"

    def __init__(self, address: str | None = None, runner: Runner | None = None,
                 cpus_per_run: int = 1, num_cpus: int | None = None) -> None:
        try:
            import ray
        except ImportError as exc:
            raise UserError(
                "--executor ray needs Ray: pip install -e '.[ray]' (or pip install "
                "'ray[default]>=2.9')"
            ) from exc
        self._ray = ray
        self.runner = runner
        self.threads = cpus_per_run
        env = thread_env(cpus_per_run)
        if os.environ.get(MAPS_ENV):
            env[MAPS_ENV] = os.environ[MAPS_ENV]
        self._owns = not ray.is_initialized()
        if self._owns:
            options = {"address": address} if address else {
                "num_cpus": num_cpus or available_cores(), "include_dashboard": False}
            try:
                ray.init(runtime_env={"env_vars": env}, log_to_driver=False,
                         configure_logging=False, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise UserError(f"cannot connect to Ray at {address!r}: {exc}") from exc
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = max(1, cpus // cpus_per_run)
        self._task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(execute)
        self._refs: dict = {}

    def submit(self, job: RunJob) -> Future:
        job = RunJob(job.name, job.config, job.run_dir, self.threads)
        ref = self._task.remote(job, self.runner)
        future = ref.future()
        self._refs[ref] = future
        future.add_done_callback(lambda _f, r=ref: self._refs.pop(r, None))
        return future

    def interrupt(self) -> None:
        # a non-forced cancel raises KeyboardInterrupt inside the task
        for ref in list(self._refs):
            self._ray.cancel(ref)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
