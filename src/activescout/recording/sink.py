"""What an episode hands its recorders: the `Recorder` protocol and its `ControlStep` record.

Three things implement it: the run folder's recorder (MCAP log and CSV tables,
:class:`activescout.episode.recorder.EpisodeRecorder`), the live Rerun view
(:class:`activescout.report.live.RerunLiveSink`) and :class:`TeeRecorder`, which joins
the first to any number of the others.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class ControlStep:
    """One control step of an episode, as every recorder receives it."""

    step: int
    planning_step: int  # -1 during the survey
    pose: np.ndarray  # (5,) x, y, z (m), yaw, pitch (deg)
    rgb: np.ndarray | None  # (H, W, 3) uint8; None when the step rendered no image
    depth_m: np.ndarray | None  # (H, W) z-depth
    true_m: np.ndarray  # (targets, 3) true target positions
    estimates_m: np.ndarray  # (targets, 2) of the config's estimator
    errors_m: np.ndarray  # (targets,) of the config's estimator
    detections: list  # sim.world.Detection of the targets detected
    visible: np.ndarray  # (cells,) bool: filter cells the view sees
    filter_weights: np.ndarray  # (filters, cells), rows as filter_target_ids
    filter_target_ids: list[int | None]  # target of each filter row; None: the spare
    seen_fraction: float  # of the free cells, in the active targets' seen buffer
    timings: dict[str, float]  # seconds per phase of the step
    #: every estimator's (targets, 2) estimates and (targets,) errors, by name
    estimates_by_estimator: dict[str, np.ndarray] = field(default_factory=dict)
    errors_by_estimator: dict[str, np.ndarray] = field(default_factory=dict)
    #: (K, 5) the pose of every scout, row 0 = ``pose``; None: one scout, at ``pose``
    scout_poses: np.ndarray | None = None
    #: (rgb, depth_m) of scouts 1.. (each (None, None) when the step rendered no image)
    scout_images: list = field(default_factory=list)


class Recorder(Protocol):
    """Where an episode's steps go."""

    #: Whether the recorder keeps the camera images (the episode renders them if it does).
    record_images: bool

    def control_step(self, record: ControlStep) -> None: ...

    def planning_step(self, step: int, planning_step: int, plan: Any, trajectory: Any,
                      belief_metrics: dict[str, float], timings: dict[str, float]) -> None:
        """The plan (``planning.planner.Plan``) and trajectory of the leg that starts at
        control step ``step``."""

    def scout_plan(self, step: int, scout: int, plan: Any, trajectory: Any) -> None:
        """The plan and trajectory of scout ``scout`` >= 1 (several scouts; scout 0's go to
        :meth:`planning_step`). A sink without this method is skipped."""

    def belief_snapshot(self, step: int, pose: np.ndarray, snapshot: dict) -> None:
        """What the belief shows of the scene (``SceneBelief.snapshot``)."""

    def warn(self, step: int, message: str) -> None: ...

    def close(self) -> None: ...


class TeeRecorder:
    """The run folder's recorder plus extra sinks: every call goes to the recorder, then
    to each sink. A sink that fails is dropped with a warning in the recording, never the
    run. ``record_images``, ``warnings`` and ``steps_done`` are the recorder's."""

    def __init__(self, recorder, *sinks: Recorder) -> None:
        self._recorder = recorder
        self._sinks = list(sinks)

    @property
    def record_images(self) -> bool:
        return self._recorder.record_images

    @property
    def warnings(self) -> list[str]:
        return self._recorder.warnings

    @property
    def steps_done(self) -> int:
        return self._recorder.steps_done

    def control_step(self, record: ControlStep) -> None:
        self._recorder.control_step(record)
        self._fan_out(record.step, lambda sink: sink.control_step(record))

    def planning_step(self, step, planning_step, plan, trajectory, belief_metrics,
                      timings) -> None:
        args = (step, planning_step, plan, trajectory, belief_metrics, timings)
        self._recorder.planning_step(*args)
        self._fan_out(step, lambda sink: sink.planning_step(*args))

    def scout_plan(self, step: int, scout: int, plan, trajectory) -> None:
        self._recorder.scout_plan(step, scout, plan, trajectory)
        # a sink that shows one scout (no scout_plan) skips the others
        self._fan_out(step, lambda sink: getattr(sink, "scout_plan", _skip)(
            step, scout, plan, trajectory))

    def belief_snapshot(self, step: int, pose: np.ndarray, snapshot: dict) -> None:
        self._recorder.belief_snapshot(step, pose, snapshot)
        self._fan_out(step, lambda sink: sink.belief_snapshot(step, pose, snapshot))

    def warn(self, step: int, message: str) -> None:
        self._recorder.warn(step, message)
        self._fan_out(step, lambda sink: sink.warn(step, message))

    def close(self) -> None:
        try:
            self._recorder.close()
        finally:
            for sink in self._sinks:
                with contextlib.suppress(Exception):  # a viewer gone away is no failure
                    sink.close()

    def _fan_out(self, step: int, call) -> None:
        for sink in list(self._sinks):
            try:
                call(sink)
            except Exception as exc:  # a live viewer must never break the recording
                self._sinks.remove(sink)
                self._recorder.warn(step, f"live sink {type(sink).__name__} dropped: {exc}")


def _skip(*_args) -> None:
    """What a sink without an optional method does."""
