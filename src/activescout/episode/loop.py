"""The episode: survey, then planning steps of control steps, every step recorded.

One planning step (the survey counts as one for the targets): the targets make their
choice for the leg (``TargetPolicy.plan``), the belief learns from what was seen,
candidate views are scored and one is chosen, and a minimum-snap trajectory to it fills
the next control steps. One control step: the targets move along the graph, the scout
moves to its next pose, renders RGB-D, detects the targets it can see, and every filter
predicts (unless the targets are stationary and ``predict_stationary`` is off) and
updates.

The episode owns the one random generator; the same seed and config give the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from activescout.belief.base import SceneBelief
from activescout.episode.config import EpisodeConfig
from activescout.episode.survey import free_position_near, reference_survey_poses, survey_poses
from activescout.maps import CityMap
from activescout.planning.objectives import OBJECTIVES
from activescout.planning.planner import Plan, ScoutPlanner
from activescout.planning.trajectory import plan_trajectory, reference_camera_sweep
from activescout.recording.metrics import tracking_errors_m
from activescout.recording.sink import ControlStep, Recorder
from activescout.sim import World
from activescout.targets import SeenBuffer, TargetPolicy, make_target_policy
from activescout.tracking import ESTIMATORS, MultiTargetTracker, make_kernel

ProgressFn = Callable[[int, int, float], None]


@dataclass
class EpisodeState:
    """What changes from step to step."""

    step: int = 0
    planning_step: int = -1  # -1 during the survey
    pose: np.ndarray = field(default_factory=lambda: np.zeros(5))
    target_cells: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    errors_m: list[np.ndarray] = field(default_factory=list)


class Episode:
    """One episode of ``config`` in the simulator ``world`` (see :func:`world_for`), the
    scout planning over ``belief`` (see :func:`activescout.belief.factory.make_belief`)."""

    def __init__(
        self,
        config: EpisodeConfig,
        world: World,
        belief: SceneBelief,
        recorder: Recorder,
        progress: ProgressFn | None = None,
    ) -> None:
        self.config = config
        self.world = world
        self.city = city = world.city
        self.rng = np.random.default_rng(config.seed)
        self.visibility_intrinsics = config.visibility_intrinsics(world.visibility_intrinsics)
        self.belief = belief
        self.tracker = MultiTargetTracker(
            city.grid,
            make_kernel(config.kernel),
            detect_prob=config.detect_prob,
            motion_rule=config.motion_rule,
            negative_update=config.negative_update,
        )
        self.targets = target_policy_for(config)
        self.seen = SeenBuffer(city.grid.n_cells)
        objective = OBJECTIVES[config.objective]
        self.planner = ScoutPlanner(
            objective=objective,
            lambda_=config.lambda_,
            choice_rule=config.choice or objective.choice_rule,
            temperature=config.choice_temperature,
            detect_prob=config.detect_prob,
            false_alarm_prob=config.false_alarm_prob,
            n_waypoints=config.candidates,
            n_particles=config.particles,
            leg_views=config.leg_views,
            cells_xy_m=city.grid.centres_m,
        )
        self.recorder = recorder
        # The camera images feed only a learning belief and the log; without either the
        # simulator needs no render (detections and seen cells come from line of sight).
        self._needs_images = self.belief.needs_images or recorder.record_images
        self.progress = progress
        self.state = EpisodeState()

    # -- the loop ---------------------------------------------------------------------
    def run(self) -> np.ndarray:
        """Run to the end; returns the (steps, targets) tracking-error table."""
        cfg = self.config
        self.state.target_cells = self.targets.reset(self.rng, self.city, cfg.targets)
        start = free_position_near(self.world, np.array(self._survey_position()))
        self._targets_plan()
        if cfg.survey == "reference":
            poses = reference_survey_poses(start, self.city.scene, cfg.survey_images, self.rng,
                                           self.world)
        else:
            poses = survey_poses(start, self.city.scene, cfg.survey_images, self.rng)
        for pose in poses:
            self._control_step(pose)
        for k in range(cfg.planning_steps):
            self.state.planning_step = k
            reset = cfg.seen_reset_before(k)
            if reset and cfg.seen_reset == "before":
                self.seen.reset()
            self._targets_plan()
            if reset and cfg.seen_reset == "reference":
                self.seen.reset()
            for pose in self._plan_leg():
                self._control_step(pose)
        return np.array(self.state.errors_m)

    def _targets_plan(self) -> None:
        self.targets.plan(self.state.target_cells, self.seen.mask, self.rng)

    def _survey_position(self) -> tuple[float, float, float]:
        x, y, _ = self.city.scene.start_m
        return (x, y, self.city.scene.survey_altitude_m)

    def _control_step(self, pose: np.ndarray) -> None:
        timer = _Timer()
        state, cfg = self.state, self.config
        if state.step > 0:
            with timer("targets"):
                state.target_cells = self.targets.step(state.target_cells, self.seen.mask, self.rng)
        state.pose = pose
        true_m = self.city.grid.points_at(self.city.scene.target_altitude_m)[state.target_cells]
        self.world.set_targets(true_m)
        with timer("render"):
            rgb, depth_m = self.world.render(pose) if self._needs_images else (None, None)
            detections = self.world.detect(
                pose, self.rng, detect_prob=cfg.detect_prob, intrinsics=self.visibility_intrinsics
            )
            visible = self.world.visible_cells(
                pose,
                intrinsics=self.visibility_intrinsics,
                max_range_m=self.world.seen_range_m,
            )
        with timer("filter"):
            self.tracker.step(
                visible,
                {d.target_index: d.position_m[:2] for d in detections},
                predict=cfg.predicts and state.step % cfg.predict_every == 0,
                rng=self.rng if cfg.negative_update == "reference" else None,
            )
            self.seen.mark(visible)
            by_estimator = {
                name: self.tracker.estimates(np.arange(cfg.targets), name) for name in ESTIMATORS
            }
        if rgb is not None:
            with timer("belief"):
                self.belief.observe(rgb, depth_m, pose)
        errors_by_estimator = {
            name: tracking_errors_m(true_m[:, :2], est) for name, est in by_estimator.items()
        }
        estimates_m, errors_m = by_estimator[cfg.estimator], errors_by_estimator[cfg.estimator]
        state.errors_m.append(errors_m)
        self.recorder.control_step(ControlStep(
            step=state.step,
            planning_step=state.planning_step,
            pose=pose,
            rgb=rgb,
            depth_m=depth_m,
            true_m=true_m,
            estimates_m=estimates_m,
            errors_m=errors_m,
            detections=detections,
            visible=visible,
            filter_weights=self.tracker.filter_weights(),
            filter_target_ids=self.tracker.row_target_ids,
            seen_fraction=float(self.seen.mask[self.city.grid.free].mean()),
            timings=timer.seconds,
            estimates_by_estimator=by_estimator,
            errors_by_estimator=errors_by_estimator,
        ))
        state.step += 1
        if self.progress:
            self.progress(state.step, cfg.total_steps, float(errors_m.mean()))

    def _plan_leg(self) -> np.ndarray:
        timer = _Timer()
        with timer("belief_update"):
            belief_metrics = self.belief.update()
        with timer("planning"):
            delay = self.config.scored_views_delay
            weights = (self.tracker.predicted_weights(delay) if delay
                       else self.tracker.filter_weights())
            plan: Plan = self.planner.plan(
                self.belief, weights, self.city.scene, self.rng, start_pose=self.state.pose
            )
        with timer("trajectory"):
            trajectory = plan_trajectory(
                self.state.pose,
                plan.goal,
                self.belief,
                n_steps=self.config.control_steps,
                turn_steps=self.config.turn_steps,
                rng=self.rng,
            )
            if self.config.camera_sweep == "reference":
                trajectory.poses = reference_camera_sweep(
                    trajectory.poses, self.state.pose, plan.goal, self.config.turn_steps,
                    self.rng,
                )
            poses = self._clear_of_buildings(trajectory.poses)
        with timer("snapshot"):
            snapshot = self.belief.snapshot(self.state.pose)
        self.recorder.belief_snapshot(self.state.step, self.state.pose, snapshot)
        # "planning" keeps the rest: candidates, detection terms, the choice
        timer.seconds.update(plan.seconds)
        timer.seconds["planning"] -= sum(plan.seconds.values())
        self.recorder.planning_step(
            self.state.step,
            self.state.planning_step,
            plan,
            trajectory,
            belief_metrics,
            timer.seconds,
        )
        return poses

    def _clear_of_buildings(self, poses: np.ndarray) -> np.ndarray:
        """The simulator never lets the scout into a real building, whatever its belief."""
        inside = self.city.inside_building(poses[:, :3])
        if inside.any():
            poses = poses.copy()
            last_free = self.state.pose
            for i in range(len(poses)):  # rare (a NeRF belief that is wrong): hold position
                if inside[i]:
                    poses[i, :3] = last_free[:3]
                last_free = poses[i]
            self.recorder.warn(
                self.state.step,
                f"{int(inside.sum())} planned poses were inside "
                "buildings; the scout held position instead",
            )
        return poses


def world_for(config: EpisodeConfig, city: CityMap) -> World:
    """The simulator of an episode of ``config`` in ``city``."""
    return World(
        city,
        config.camera_intrinsics,
        detect_rule=config.detect_rule,
        detect_range_m=config.detect_range_m,
        seen_range_m=config.seen_range_m,
        visibility=config.visibility,
    )


def target_policy_for(config: EpisodeConfig) -> TargetPolicy:
    """The config's target policy with its options."""
    options = {}
    if config.target_policy == "evasive":
        options["edges_per_step"] = config.evasive_edges_per_step
    return make_target_policy(config.target_policy, **options)


class _Timer:
    """Accumulates wall time per phase for the metrics table."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def __call__(self, phase: str) -> _Timer:
        self._phase = phase
        return self

    def __enter__(self) -> None:
        self._t0 = time.perf_counter()

    def __exit__(self, *exc) -> None:
        elapsed = time.perf_counter() - self._t0
        self.seconds[self._phase] = self.seconds.get(self._phase, 0.0) + elapsed
