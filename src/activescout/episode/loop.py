"""The episode: survey, then planning steps of control steps, every step recorded.

One planning step (the survey counts as one for the targets): the targets make their
choice for the leg (``TargetPolicy.plan``), the belief learns from what was seen,
candidate views are scored and one is chosen, and a minimum-snap trajectory to it fills
the next control steps. One control step: the targets move along the graph, the scout
moves to its next pose, renders RGB-D, detects the targets it can see, and every filter
predicts (unless the targets are stationary and ``predict_stationary`` is off) and
updates.

With ``scouts`` = K > 1 every scout has its own survey start (episode.scouts), its own
leg each planning step (planned jointly: ScoutPlanner.plan_joint, the greedy order
rotating by one scout each planning step) and its own view each control step; the one
filter bank takes the detections of all scouts and the no-detection evidence of the
union of their views (a cell counts as seen if any scout sees it) in one update per
control step, and the targets' seen buffer is that union too. A NeRF belief learns from
every scout's images, and the log records them (scout k >= 1 under ``/scout_k/camera``).

The episode owns the one random generator; the same seed and config give the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from activescout.belief.base import SceneBelief
from activescout.belief.factory import ground_truth_belief
from activescout.episode.config import EpisodeConfig
from activescout.episode.scouts import closest_pair_m, survey_starts
from activescout.episode.survey import reference_survey_poses, survey_poses
from activescout.maps import CityMap
from activescout.planning.flight import FlightModel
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
    pose: np.ndarray = field(default_factory=lambda: np.zeros(5))  # scout 0's
    poses: np.ndarray = field(default_factory=lambda: np.zeros((1, 5)))  # (K, 5) every scout's
    target_cells: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    errors_m: list[np.ndarray] = field(default_factory=list)
    #: (K, P, 5) the legs the last planning step's lookahead planned next (carry_plan)
    next_legs: np.ndarray | None = None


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
        starts_m: np.ndarray | None = None,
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
            spare_prior=config.spare_prior,
            support=city.walkable if config.filter_cells == "walkable" else None,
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
            aimed_candidates=config.aimed_candidates,
            aim_radius_m=config.aim_radius_m,
            control_steps=config.control_steps,
            turn_steps=config.turn_steps,
            horizon=config.horizon,
            flight_weight=config.flight_cost,
        )
        #: the true map, scoring the same candidates for planning.csv (audit_true_map)
        self.audit = ground_truth_belief(config, world) if config.audit_true_map else None
        self.recorder = recorder
        # The camera images feed only a learning belief and the log; without either the
        # simulator needs no render (detections and seen cells come from line of sight).
        self._needs_images = self.belief.needs_images or recorder.record_images
        self.progress = progress
        self.state = EpisodeState()
        #: (K, 3) the scouts' survey starts: ``starts_m`` (the runner's, checked before it
        #: made the run folder) or those of the config (episode.scouts.survey_starts)
        self.starts_m = starts_m if starts_m is not None else survey_starts(
            city.scene, world, config.scouts, config.scout_separation_m)

    # -- the loop ---------------------------------------------------------------------
    def run(self) -> np.ndarray:
        """Run to the end; returns the (steps, targets) tracking-error table."""
        cfg = self.config
        self.state.target_cells = self.targets.reset(self.rng, self.city, cfg.targets)
        self._targets_plan()
        surveys = np.stack([self._survey(start) for start in self.starts_m], axis=1)  # (S, K, 5)
        for poses in surveys:
            self._control_step(poses)
        for k in range(cfg.planning_steps):
            self.state.planning_step = k
            reset = cfg.seen_reset_before(k)
            if reset and cfg.seen_reset == "before":
                self.seen.reset()
            self._targets_plan()
            if reset and cfg.seen_reset == "reference":
                self.seen.reset()
            for poses in self._plan_legs():
                self._control_step(poses)
        return np.array(self.state.errors_m)

    def _survey(self, start_m: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.survey == "reference":
            return reference_survey_poses(start_m, self.city.scene, cfg.survey_images,
                                          self.rng, self.world)
        return survey_poses(start_m, self.city.scene, cfg.survey_images, self.rng)

    def _targets_plan(self) -> None:
        self.targets.plan(self.state.target_cells, self.seen.mask, self.rng)
        if self.config.hiding_model:  # the filters know the targets' rule
            self.tracker.move(self.targets.transition(self.seen.mask))

    def _control_step(self, poses: np.ndarray) -> None:
        """One control step of the scouts at ``poses`` (K, 5)."""
        timer = _Timer()
        state, cfg = self.state, self.config
        if state.step > 0:
            with timer("targets"):
                state.target_cells = self.targets.step(state.target_cells, self.seen.mask, self.rng)
        pose = poses[0]
        state.poses, state.pose = poses, pose
        true_m = self.city.grid.points_at(self.city.scene.target_altitude_m)[state.target_cells]
        self.world.set_targets(true_m)
        with timer("render"):
            images = self._render(poses)
            rgb, depth_m = images[0]
            detections = self._detect(poses)
            # a cell is seen if any scout sees it; one batched call for all scouts
            visible = self.world.visible_cells(
                poses,
                intrinsics=self.visibility_intrinsics,
                max_range_m=self.world.seen_range_m,
            ).any(axis=0)
            # what the filters' miss update counts as seen (the targets hide from `visible`)
            filter_visible = (visible if cfg.filter_sees == "point"
                              else self.world.sprite_cells(poses).any(axis=0))
        with timer("filter"):
            self.tracker.step(
                filter_visible,
                {d.target_index: d.position_m[:2] for d in detections},
                predict=cfg.predicts and state.step % cfg.predict_every == 0,
                rng=self.rng if cfg.negative_update == "reference" else None,
            )
            self.seen.mark(visible)
            by_estimator = {
                name: self.tracker.estimates(np.arange(cfg.targets), name) for name in ESTIMATORS
            }
        if any(image is not None for image, _ in images):
            with timer("belief"):  # a NeRF ensemble learns from every scout's images
                for (image, depth), scout_pose in zip(images, poses, strict=True):
                    if image is not None:
                        self.belief.observe(image, depth, scout_pose)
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
            scout_poses=poses,
            scout_images=images[1:],
        ))
        state.step += 1
        if self.progress:
            self.progress(state.step, cfg.total_steps, float(errors_m.mean()))

    def _render(self, poses: np.ndarray) -> list[tuple]:
        """(rgb, depth_m) of every scout; (None, None) when neither the belief nor the log
        takes images."""
        return [self.world.render(pose) if self._needs_images else (None, None)
                for pose in poses]

    def _detect(self, poses: np.ndarray) -> list:
        """Detections of every scout (a draw per scout and target, scouts in order), one
        per target: the first scout's that detected it."""
        by_target = {}
        for pose in poses:
            for d in self.world.detect(pose, self.rng, detect_prob=self.config.detect_prob,
                                       intrinsics=self.visibility_intrinsics):
                by_target.setdefault(d.target_index, d)
        return list(by_target.values())

    def _weights_to_score(self, delay: int) -> np.ndarray:
        """(F', N) the filter rows the planner scores views against, predicted ``delay``
        motion steps ahead (0: as they are)."""
        weights = (self.tracker.predicted_weights(delay) if delay
                   else self.tracker.filter_weights())
        return self.tracker.rows_to_score(
            weights, known_targets=self.config.targets if self.config.spare_rows == "missing"
            else None)

    def _plan_legs(self) -> np.ndarray:
        """(control_steps, K, 5) the poses of every scout's next leg."""
        timer, cfg, state = _Timer(), self.config, self.state
        with timer("belief_update"):
            belief_metrics = self.belief.update()
        with timer("planning"):
            weights = self._weights_to_score(cfg.scored_views_delay)
            ahead = [self._weights_to_score(delay) for delay in cfg.ahead_delays] or None
            first = state.planning_step % cfg.scouts  # the greedy order rotates
            plans: list[Plan] = self.planner.plan_joint(
                self.belief, weights, self.city.scene, self.rng, cfg.scouts,
                start_poses=state.poses,
                order=[(first + j) % cfg.scouts for j in range(cfg.scouts)],
                joint=cfg.joint, separation_m=cfg.scout_separation_m,
                trajectory_for=lambda _k, start, goal: self._trajectory(start, goal),
                audit=self.audit,
                ahead_weights=ahead,
                carried=state.next_legs,
                flight=self._flight_model(),
            )
            state.next_legs = self._legs_to_carry(plans)
        with timer("trajectory"):
            legs = np.stack([self._clear_of_buildings(plan.trajectory.poses, start)
                             for plan, start in zip(plans, state.poses, strict=True)], axis=1)
        with timer("snapshot"):
            snapshot = self.belief.snapshot(state.pose)
        self.recorder.belief_snapshot(state.step, state.pose, snapshot)
        # "planning" keeps the rest: candidates, detection terms, the choice
        plan = plans[0]
        for phase, seconds in plan.seconds.items():
            timer.seconds[phase] = timer.seconds.get(phase, 0.0) + seconds
        timer.seconds["planning"] -= sum(plan.seconds.values())
        self.recorder.planning_step(
            state.step,
            state.planning_step,
            plan,
            plan.trajectory,
            belief_metrics,
            timer.seconds,
        )
        for k in range(1, cfg.scouts):
            self.recorder.scout_plan(state.step, k, plans[k], plans[k].trajectory)
        self._warn_close_legs(legs)
        return legs

    def _flight_model(self) -> FlightModel | None:
        """The targets' next move for the planner's flight cost: their rule given the
        seen buffer; None without ``flight_cost``, after the last planning step, or when
        the buffer is emptied before the targets next choose (the views then move no one)."""
        cfg, k = self.config, self.state.planning_step
        emptied = cfg.seen_reset == "before" and cfg.seen_reset_before(k + 1)
        if not cfg.flight_cost or emptied or k + 1 >= cfg.planning_steps:
            return None
        grid = self.city.grid
        return FlightModel(self.seen.mask, self.targets.transition, grid.centres_m,
                           grid.cell_size_m)

    def _legs_to_carry(self, plans: list[Plan]) -> np.ndarray | None:
        """(K, P, 5) the next legs of the lookahead (``carry_plan``), one per scout; None
        without it or when a scout held (the pools then stay as drawn for every scout)."""
        if not self.config.carry_plan:
            return None
        legs = [plan.next_leg for plan in plans]
        return None if any(leg is None for leg in legs) else np.stack(legs)

    def _trajectory(self, start_pose: np.ndarray, goal: np.ndarray):
        cfg = self.config
        trajectory = plan_trajectory(
            start_pose,
            goal,
            self.belief,
            n_steps=cfg.control_steps,
            turn_steps=cfg.turn_steps,
            rng=self.rng,
        )
        if cfg.camera_sweep == "reference":
            trajectory.poses = reference_camera_sweep(
                trajectory.poses, start_pose, goal, cfg.turn_steps, self.rng,
            )
        return trajectory

    def _warn_close_legs(self, legs: np.ndarray) -> None:
        """The planner keeps the scouts' legs ``scout_separation_m`` apart at every
        control step (planning.planner.paths_apart); the simulator's hold outside a real
        building can still bring two closer, recorded as a warning (never with one scout)."""
        if not self.config.scout_separation_m:
            return
        closest = closest_pair_m(legs)
        if closest < self.config.scout_separation_m:
            self.recorder.warn(self.state.step, f"two scouts pass {closest:.1f} m apart on "
                               f"this leg (under --scout-separation-m "
                               f"{self.config.scout_separation_m:g})")

    def _clear_of_buildings(self, poses: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
        """The simulator never lets a scout into a real building, whatever its belief."""
        inside = self.city.inside_building(poses[:, :3])
        if inside.any():
            poses = poses.copy()
            last_free = start_pose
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
        cell_altitude_m=config.cell_altitude_m,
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
