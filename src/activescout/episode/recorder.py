"""`EpisodeRecorder`: what an episode writes each step, into tables and the MCAP log."""

from __future__ import annotations

import time

import numpy as np

from activescout.camera import POSE_FIELDS
from activescout.recording import topics
from activescout.recording.mcap_log import EpisodeLog
from activescout.recording.run_folder import CsvTable
from activescout.recording.sink import ControlStep

PLAN_PHASES = (
    "belief_update", "visibility", "scene_scoring", "planning", "trajectory", "snapshot"
)
STEP_PHASES = ("targets", "render", "filter", "belief", "recording")
FILTER_FLOOR = 1e-3  # filter cells below this fraction of their filter's peak are not logged


def _estimator_columns(estimates: dict, errors: dict) -> dict:
    """``est_{name}_x_{i}``, ``est_{name}_y_{i}``, ``error_{name}_m_{i}`` of every estimator
    (the plain ``est_x_{i}`` / ``error_m_{i}`` columns are those of the config's one)."""
    row = {}
    for name, est in estimates.items():
        for i, (e, err) in enumerate(zip(est, errors[name], strict=True)):
            row.update({f"est_{name}_x_{i}": e[0], f"est_{name}_y_{i}": e[1],
                        f"error_{name}_m_{i}": err})
    return row


class EpisodeRecorder:
    """The run folder's :class:`~activescout.recording.sink.Recorder`: ``episode.mcap``,
    ``metrics.csv`` (a row per control step) and ``planning.csv`` (a row per candidate of
    every scout)."""

    def __init__(
        self,
        log: EpisodeLog,
        metrics: CsvTable,
        planning: CsvTable,
        grid,
        target_altitude_m: float,
        record_images: bool = True,
        belief_metrics: tuple[str, ...] = (),
    ) -> None:
        self.log, self.metrics, self.planning = log, metrics, planning
        self.grid = grid
        self.target_altitude_m = target_altitude_m
        self.record_images = record_images
        self.warnings: list[str] = []
        self.steps_done = 0
        # Planning-step values go on the first control step of the leg they planned, so
        # that summing a timing column over rows counts each planning step once.
        self._blank_planning = {
            "chosen_score": np.nan,
            **{f"time_{k}_s": 0.0 for k in PLAN_PHASES},
            **{f"belief_{k}": np.nan for k in belief_metrics},
        }
        self._pending_planning = dict(self._blank_planning)
        self._belief_names = belief_metrics
        self._planning_step = -1

    def control_step(self, record: ControlStep) -> None:
        t0 = time.perf_counter()
        r, step = record, record.step
        if self.record_images:
            self.log.camera(step, r.pose, r.rgb, r.depth_m)
        else:
            self.log.transform(step, r.pose)
        ids = np.arange(len(r.true_m), dtype=np.float32)
        self.log.points(topics.TARGETS_TRUE, step, r.true_m, {"target": ids})
        est = np.column_stack([r.estimates_m,
                               np.full(len(r.estimates_m), self.target_altitude_m)])
        self.log.points(topics.TARGETS_ESTIMATE, step, est, {"target": ids})
        self._filters(step, r.filter_weights, r.filter_target_ids)
        seen = self.grid.points_at(0.5)[np.asarray(r.visible, dtype=bool)]
        self.log.points(topics.VISIBLE_CELLS, step, seen)
        for k, pose in enumerate(self._extra_poses(r), start=1):
            self.log.pose(topics.extra_scout(k, "pose"), step, pose)
            rgb, depth_m = r.scout_images[k - 1] if r.scout_images else (None, None)
            if self.record_images and rgb is not None:
                self.log.camera(step, pose, rgb, depth_m, prefix=topics.extra_scout(k, "camera"))
        self.log.end_step()
        timings = {**r.timings, "recording": time.perf_counter() - t0}
        row = self._row(r, timings)
        row.update(_estimator_columns(r.estimates_by_estimator, r.errors_by_estimator))
        self.metrics.write(row)
        self.steps_done = step + 1

    def _filters(self, step: int, weights: np.ndarray, row_target_ids) -> None:
        keep = weights >= FILTER_FLOOR * weights.max(axis=1, keepdims=True)
        rows, cells = np.nonzero(keep)
        xyz = self.grid.points_at(0.0)[cells]
        ids = [-1 if i is None else i for i in row_target_ids]  # -1: the spare
        target_ids = np.asarray(ids, dtype=np.float32)[rows]
        self.log.points(
            topics.FILTERS,
            step,
            xyz,
            {
                "weight": weights[rows, cells],
                "filter": rows.astype(np.float32),
                "target": target_ids,
            },
        )

    def _row(self, r: ControlStep, timings: dict[str, float]) -> dict:
        step, planning_step = r.step, r.planning_step
        row = {
            "step": step,
            "planning_step": planning_step,
            "phase": "survey" if planning_step < 0 else "plan",
        }
        row.update({name: float(v) for name, v in zip(POSE_FIELDS, r.pose, strict=True)})
        for k, pose in enumerate(self._extra_poses(r), start=1):  # x_m_1, y_m_1, ...
            row.update({f"{name}_{k}": float(v)
                        for name, v in zip(POSE_FIELDS, pose, strict=True)})
        for i, (t, e, err) in enumerate(zip(r.true_m, r.estimates_m, r.errors_m, strict=True)):
            row.update(
                {
                    f"true_x_{i}": t[0],
                    f"true_y_{i}": t[1],
                    f"est_x_{i}": e[0],
                    f"est_y_{i}": e[1],
                    f"error_m_{i}": err,
                }
            )
        row["mean_error_m"] = float(np.mean(r.errors_m))
        row["detected"] = " ".join(str(d.target_index) for d in r.detections)
        row["seen_fraction"] = r.seen_fraction
        row.update({f"time_{k}_s": timings.get(k, 0.0) for k in STEP_PHASES})
        row.update(self._pending_planning)
        self._pending_planning = dict(self._blank_planning)
        return row

    def planning_step(self, step, planning_step, plan, trajectory, belief_metrics, timings) -> None:
        w, p, _ = plan.particles.shape
        particles = plan.particles.reshape(-1, 5)
        candidate = np.repeat(np.arange(w), p).astype(np.float32)
        self.log.points(
            topics.CANDIDATES,
            step,
            particles[:, :3],
            {
                "score": np.repeat(plan.scores, p),
                "candidate": candidate,
                "chosen": (candidate == plan.chosen).astype(np.float32),
            },
        )
        self.log.points(topics.GOAL, step, plan.goal[None, :3])
        self.log.points(topics.TRAJECTORY, step, trajectory.poses[:, :3])
        for message in trajectory.warnings:
            self.warn(step, message)
        self._planning_step = planning_step
        self._candidate_rows(step, 0, plan)
        self._pending_planning = {
            "chosen_score": plan.chosen_score,
            **{f"time_{k}_s": timings.get(k, 0.0) for k in PLAN_PHASES},
            **{f"belief_{k}": belief_metrics.get(k, np.nan) for k in self._belief_names},
        }

    def _candidate_rows(self, step: int, scout: int, plan) -> None:
        """planning.csv: a row per candidate of ``scout`` (none chosen when it held)."""
        for c in range(len(plan.scores)):
            row = {
                "planning_step": self._planning_step,
                "step": step,
                "scout": scout,
                "candidate": c,
                "chosen": int(c == plan.chosen),
                "score": plan.scores[c],
                "detection_sum": plan.detection_terms[c].sum(),
            }
            if plan.true_detection_terms is not None:
                row["detection_sum_true"] = plan.true_detection_terms[c].sum()
            if plan.ahead_terms is not None:
                row["detection_sum_ahead"] = plan.ahead_terms[c]
            if plan.flight_terms is not None:
                row["flight_cost"] = plan.flight_terms[c]
            row.update({f"scene_{k}": v[c] for k, v in plan.scene_terms.items()})
            row["detection_by_filter"] = " ".join(f"{v:.6g}" for v in plan.detection_terms[c])
            row.update(
                {name: float(v) for name, v in zip(POSE_FIELDS, plan.waypoints[c], strict=True)}
            )
            self.planning.write(row)

    @staticmethod
    def _extra_poses(r: ControlStep) -> np.ndarray:
        """(K - 1, 5) the poses of scouts 1.. (none with one scout)."""
        return np.zeros((0, 5)) if r.scout_poses is None else np.asarray(r.scout_poses)[1:]

    def scout_plan(self, step: int, scout: int, plan, trajectory) -> None:
        """Scout ``scout`` >= 1: its goal and trajectory under its own topics, its
        candidates in planning.csv (``scout`` column; metrics.csv's planning columns hold
        scout 0's). Called after :meth:`planning_step` of the same planning step."""
        self.log.points(topics.extra_scout(scout, "goal"), step, plan.goal[None, :3])
        self.log.points(topics.extra_scout(scout, "trajectory"), step, trajectory.poses[:, :3])
        for message in trajectory.warnings:
            self.warn(step, f"scout {scout}: {message}")
        self._candidate_rows(step, scout, plan)

    def belief_snapshot(self, step: int, pose: np.ndarray, snapshot: dict) -> None:
        """The belief's view of the scene (NeRF render at the scout's pose, occupancy)."""
        if "rgb" in snapshot:
            self.log.camera(step, pose, snapshot["rgb"], snapshot["depth_m"],
                            prefix=topics.NERF_CAMERA)
        if "occupied_m" in snapshot:
            self.log.points(topics.NERF_OCCUPIED, step, snapshot["occupied_m"])

    def warn(self, step: int, message: str) -> None:
        self.warnings.append(f"step {step}: {message}")
        self.log.text(step, message, level=3)

    def close(self) -> None:
        self.log.close()
        self.metrics.close()
        self.planning.close()
