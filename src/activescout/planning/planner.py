"""The scout's planner: candidate views scored by an objective over a belief, one chosen.

A scout policy is three swappable parts: the belief it plans with (known map or NeRF),
the objective (:data:`~activescout.planning.objectives.OBJECTIVES`: mutual information,
the greedy MAP baseline, a random draw, the reference code's scores) and the choice rule
(multinomial sampling, softmax, argmax). The names on the command line pick all three.

Several scouts (:meth:`ScoutPlanner.plan_joint`): the planner orchestrates, drawing every
scout's candidates, one batched visibility call, the greedy order and the separation rule
(:func:`paths_apart`, docs/design.md "Several scouts"); how a view adds to the views
earlier scouts chose is the objective's (:meth:`~activescout.planning.objectives.Objective.gain`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from activescout.belief.base import SCENE_TERMS, SceneBelief
from activescout.planning.candidates import entropy_aims, sample_candidates
from activescout.planning.choose import choose
from activescout.planning.flight import FlightModel, flight_cost
from activescout.planning.objectives import Objective, reference_choice
from activescout.planning.trajectory import Trajectory, nominal_legs


@dataclass
class Plan:
    """One planning step's candidates, their scores and the choice."""

    particles: np.ndarray  # (W, P, 5) pose particles around each waypoint
    waypoints: np.ndarray  # (W, 5) the waypoint each candidate flies to
    detection_terms: np.ndarray  # (W, F) per filter, averaged over the particles
    scene_terms: dict[str, np.ndarray]  # term -> (W,)
    scores: np.ndarray  # (W,) the objective
    chosen: int  # -1: the scout holds (``held``)
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per part
    #: the chosen leg (``plan_joint`` with ``trajectory_for``, or a hold)
    trajectory: Trajectory | None = None
    #: (T, 3) where the scout is at each control step of the leg: the trajectory's
    #: positions, else the chosen candidate's nominal leg; None without a start pose
    positions_m: np.ndarray | None = None
    #: no admissible candidate: the scout holds its pose at ``hold_pose`` for the leg
    held: bool = False
    hold_pose: np.ndarray | None = None
    #: chosen candidates dropped because their trajectories broke the separation
    rejected: int = 0
    #: (W, F) the detection terms over the true map (``plan_joint``'s ``audit``): each
    #: candidate alone against the filters, as a gt-* scout would score it; None unaudited
    true_detection_terms: np.ndarray | None = None
    #: (W,) with ``horizon`` > 1: the detection gain, summed over the filters, of the
    #: greedy rollout of the legs after each candidate (in ``scores`` times lambda)
    ahead_terms: np.ndarray | None = None
    #: (W, P, 5) with ``horizon`` > 1: the pose particles of the leg the rollout takes
    #: after each candidate, its first pick (:meth:`ScoutPlanner._ahead`)
    ahead_next: np.ndarray | None = None
    #: (W,) with ``flight_weight`` and a flight model: the spatial width (nats, summed over
    #: the filters) the targets' next move gains from each candidate's seen cells
    #: (planning.flight; in ``scores`` times -lambda times ``flight_weight``)
    flight_terms: np.ndarray | None = None

    @property
    def goal(self) -> np.ndarray:
        return self.hold_pose if self.held else self.waypoints[self.chosen]

    @property
    def next_leg(self) -> np.ndarray | None:
        """(P, 5) the leg the lookahead planned after the chosen one; None without a
        rollout or for a scout that held."""
        return None if self.held or self.ahead_next is None else self.ahead_next[self.chosen]

    @property
    def chosen_score(self) -> float:
        return float("nan") if self.held else float(self.scores[self.chosen])


#: ``trajectory_for(scout, start_pose (5,), goal_pose (5,))``: the leg a scout flies
TrajectoryFn = Callable[[int, np.ndarray, np.ndarray], Trajectory]


@dataclass(frozen=True)
class ScoutPlanner:
    objective: Objective
    lambda_: float
    choice_rule: str  # planning.choose.CHOICE_RULES
    detect_prob: float
    false_alarm_prob: float
    n_waypoints: int
    n_particles: int
    temperature: float = 1.0  # of the softmax rule
    # views scored along the leg besides the final turn (0: the turn only, the paper)
    leg_views: int = 0
    # (N, 2) filter cell centres, for objectives that measure distances (``var``) and
    # for aimed candidates
    cells_xy_m: np.ndarray | None = None
    # of the n_waypoints, how many are drawn near cells where the filters' entropy is
    # (planning.candidates.entropy_aims) instead of uniformly; 0: all uniform (the paper)
    aimed_candidates: int = 0
    aim_radius_m: float = 50.0
    # the legs' timing, for the nominal legs of the separation rule (several scouts)
    control_steps: int = 30
    turn_steps: int = 10
    # planning steps a candidate is scored over: 1 = its own leg and turn (the paper's,
    # myopic); H > 1 adds a greedy rollout of H - 1 legs after it (:meth:`_ahead`)
    horizon: int = 1
    # nats of the filters' spatial width gained in the targets' next move (planning.flight),
    # per nat of detection information, subtracted from a candidate's score; 0: not scored
    flight_weight: float = 0.0

    def plan(
        self,
        belief: SceneBelief,
        weights: np.ndarray,
        scene,
        rng: np.random.Generator,
        start_pose: np.ndarray | None = None,
    ) -> Plan:
        """Score ``n_waypoints`` candidate distributions of ``n_particles`` poses each.

        ``weights`` (F, N) are the filters the views are scored against (after this
        step's update, or predicted to the time of the views); the score of a candidate
        is the expectation of the objective over its particles. With ``leg_views`` and
        ``start_pose``, a candidate's visibility also counts what the scout sees on its
        way there (:func:`leg_visibility`)."""
        starts = None if start_pose is None else np.asarray(start_pose, dtype=float)[None]
        return self.plan_joint(belief, weights, scene, rng, 1, start_poses=starts)[0]

    def plan_joint(
        self,
        belief: SceneBelief,
        weights: np.ndarray,
        scene,
        rng: np.random.Generator,
        n_scouts: int,
        start_poses: np.ndarray | None = None,
        order: list[int] | None = None,
        joint: str = "greedy",
        separation_m: float = 0.0,
        trajectory_for: TrajectoryFn | None = None,
        audit: SceneBelief | None = None,
        ahead_weights: list[np.ndarray] | None = None,
        carried: np.ndarray | None = None,
        flight: FlightModel | None = None,
    ) -> list[Plan]:
        """One plan per scout (in scout order), each as :meth:`plan` scores them.

        Every scout draws its own candidates; the visibility of all scouts' candidates is
        one batched call. The scouts then choose in ``order`` (default 0..K-1), each
        among its admissible candidates (:meth:`_admissible`: waypoints and paths that keep
        ``separation_m`` from the other scouts); ``trajectory_for(scout, start_pose,
        goal_pose)`` plans the chosen candidate's leg (:attr:`Plan.trajectory`), which is
        checked by the same rule (:meth:`_fly`): a leg that breaks it (a detour around a
        building, where the nominal straight leg did not) drops the candidate and the
        choice is drawn again from the rest. A scout with no admissible candidate holds
        its pose for the leg (:meth:`_hold`, safe by the rule).

        ``joint="greedy"`` (sequential greedy): scout j scores candidate c by
        :meth:`Objective.gain <activescout.planning.objectives.Objective.gain>`, what its
        view adds to the (particle-averaged) views the scouts before it chose (the exact
        joint-observation gain for ``mi`` and ``var``; the objective's docstring says
        which and why), plus its own scene term. ``joint="independent"``: every scout
        scores its candidates alone against the same filters (two scouts may pick the
        same view), the baseline the greedy rule must beat.

        ``audit``: a second belief (the true map) that scores the same candidates
        (:meth:`_audit`) without touching the choice or ``rng``. ``ahead_weights``: with
        ``horizon`` > 1, the filters (F, N) each later leg of the lookahead is scored
        against, one per leg (predicted to its time); None: ``weights`` (open loop).
        ``carried`` (K, P, 5): one candidate per scout that its pool holds besides the
        fresh draws, as its last (the leg the previous step's rollout planned after
        the one flown, :attr:`Plan.next_leg`); the draws are those without it.
        ``flight``: the targets' next move given the seen buffer; with ``flight_weight``
        each candidate's score loses what its seen cells add to the filters' width in
        that move (:func:`~activescout.planning.flight.flight_cost`, given the views the
        scouts before it chose under ``joint="greedy"``)."""
        order = list(range(n_scouts)) if order is None else list(order)
        particles = np.stack([self._sample(belief, scene, weights, rng)
                              for _ in range(n_scouts)])
        if carried is not None:
            particles = np.concatenate([particles, np.asarray(carried)[:, None]], axis=1)
        t0 = time.perf_counter()
        visibility = self._visibility(belief, particles, start_poses, weights.shape[1])
        pools = self._pools(belief, scene, weights, rng, visibility is not None)
        seconds = {"visibility": time.perf_counter() - t0, "scene_scoring": 0.0,
                   "trajectory": 0.0}
        starts = None if start_poses is None else np.asarray(start_poses, dtype=float)
        plans: dict[int, Plan] = {}
        chosen_views: list[np.ndarray] = []  # (N,) each, greedy only
        for i, k in enumerate(order):
            reserved = self._reserved(plans, order[:i], order[i + 1:], starts)
            keep = self._admissible(particles[k, :, 0], plans, starts, k, reserved,
                                    separation_m)
            if not keep.any():
                plans[k] = self._hold(_unscored(particles[k], len(weights)), starts, k)
                continue
            own = particles[k][keep]
            own_visibility = None if visibility is None else visibility[k][keep]
            plan = self._score_and_choose(belief, weights, rng, own, own_visibility,
                                          chosen_views if joint == "greedy" else [], pools,
                                          ahead_weights, flight)
            seconds["scene_scoring"] += plan.seconds.pop("scene_scoring")
            seconds["visibility"] += plan.seconds.pop("ahead")
            if trajectory_for is not None:
                t1 = time.perf_counter()
                plan = self._fly(plan, k, starts, trajectory_for, reserved, separation_m, rng)
                seconds["trajectory"] += time.perf_counter() - t1
            elif starts is not None:
                plan.positions_m = nominal_legs(starts[k, :3], plan.goal[None, :3],
                                                self.control_steps, self.turn_steps)[0]
            plans[k] = plan
            if own_visibility is not None and not plan.held:
                chosen_views.append(own_visibility[plan.chosen].mean(axis=0))
        out = [plans[k] for k in range(n_scouts)]
        if audit is not None:
            for k, plan in enumerate(out):
                self._audit(plan, audit, weights, None if starts is None else starts[k])
        out[0].seconds = seconds  # the planning step's timings, once
        return out

    def _audit(self, plan: Plan, audit: SceneBelief, weights: np.ndarray,
               start_pose: np.ndarray | None) -> None:
        """Set ``plan.true_detection_terms``: the detection term of each of its
        candidates (its turn and, with ``leg_views``, its leg) with ``audit``'s visibility,
        alone against ``weights``; NaN for a scout that held. A fixed generator, so the
        episode's draws are untouched (only the reference objectives draw at all)."""
        n_waypoints, n_particles = plan.particles.shape[:2]
        if plan.held:
            plan.true_detection_terms = np.full((n_waypoints, len(weights)), np.nan)
            return
        starts = None if start_pose is None else np.asarray(start_pose, dtype=float)[None]
        visibility = self._visibility(audit, plan.particles[None], starts, weights.shape[1])[0]
        flat = visibility.reshape(n_waypoints * n_particles, -1)
        terms = self.objective.gain(weights, flat, np.zeros((0, flat.shape[1])),
                                    self.detect_prob, self.false_alarm_prob,
                                    np.random.default_rng(0), cells_xy_m=self.cells_xy_m)
        plan.true_detection_terms = terms.reshape(n_waypoints, n_particles, -1).mean(axis=1)

    def _reserved(self, plans: dict[int, Plan], before: list[int], after: list[int],
                  starts: np.ndarray | None) -> np.ndarray:
        """(R, T + 1, 3) the positions, from the leg's start (time 0) to its end, that a
        scout must keep clear of: the chosen trajectories of the scouts before it, and
        the current positions of those after it (each of which may have to hold there)."""
        if starts is None:
            return np.zeros((0, self.control_steps + 1, 3))
        paths = [np.vstack([starts[j, :3], plans[j].positions_m]) for j in before
                 if plans[j].positions_m is not None]
        paths += [np.repeat(starts[j, None, :3], self.control_steps + 1, axis=0)
                  for j in after]
        return np.array(paths).reshape(-1, self.control_steps + 1, 3)

    def _admissible(self, waypoints: np.ndarray, plans: dict[int, Plan],
                    starts: np.ndarray | None, k: int, reserved: np.ndarray,
                    separation_m: float) -> np.ndarray:
        """(W,) the candidates of scout ``k`` whose waypoints and straight nominal legs
        (:func:`~activescout.planning.trajectory.nominal_legs`) keep the separation."""
        taken = np.array([p.goal for p in plans.values() if not p.held]).reshape(-1, 5)
        keep = far_enough(waypoints, taken, separation_m)
        if starts is None or not len(reserved) or not separation_m:
            return keep
        legs = nominal_legs(starts[k, :3], waypoints[:, :3], self.control_steps,
                            self.turn_steps)
        start = np.broadcast_to(starts[k, :3], (len(legs), 1, 3))
        return keep & paths_apart(np.concatenate([start, legs], axis=1), reserved,
                                  separation_m)

    def _fly(self, plan: Plan, k: int, starts: np.ndarray, trajectory_for: TrajectoryFn,
             reserved: np.ndarray, separation_m: float, rng: np.random.Generator) -> Plan:
        """The plan with its chosen candidate's trajectory; a candidate whose trajectory
        comes closer than the separation to ``reserved`` is dropped and the choice drawn
        again among the rest (the choice rule's distribution over the candidates whose
        trajectories keep it); none left: :meth:`_hold`."""
        tried = np.zeros(len(plan.scores), dtype=bool)
        while True:
            trajectory = trajectory_for(k, starts[k], plan.goal)
            path = np.vstack([starts[k, :3], trajectory.poses[:, :3]])[None]
            if not len(reserved) or paths_apart(path, reserved, separation_m)[0]:
                plan.trajectory, plan.positions_m = trajectory, trajectory.poses[:, :3]
                return plan
            tried[plan.chosen] = True
            plan.rejected = int(tried.sum())
            if tried.all():
                return self._hold(plan, starts, k)
            rest = np.flatnonzero(~tried)
            plan.chosen = int(rest[self._choose(plan.detection_terms[rest],
                                                plan.scores[rest], rng)])

    def _hold(self, plan: Plan, starts: np.ndarray | None, k: int) -> Plan:
        """``plan`` with scout ``k`` holding its start pose for the whole leg (position
        and camera): safe, since every scout planned before it kept the separation from
        its start (:meth:`_reserved`) and every one after keeps it from this hold."""
        if starts is None:
            raise ValueError(f"scout {k} has no admissible candidate and no start pose to "
                             "hold")
        pose = np.asarray(starts[k], dtype=float)
        plan.held, plan.chosen, plan.hold_pose = True, -1, pose
        poses = np.repeat(pose[None], self.control_steps, axis=0)
        plan.trajectory = Trajectory(poses, ["no admissible candidate keeps the separation "
                                             "from the other scouts; holding the pose"],
                                     pose[None, :3].copy(), "hold")
        plan.positions_m = poses[:, :3]
        return plan

    def _sample(self, belief: SceneBelief, scene, weights: np.ndarray,
                rng: np.random.Generator) -> np.ndarray:
        aims = None
        if self.aimed_candidates:
            if self.cells_xy_m is None:
                raise ValueError("aimed candidates need the planner's cells_xy_m")
            aims = entropy_aims(rng, weights, self.cells_xy_m, self.aimed_candidates)
        return sample_candidates(
            rng,
            belief,
            bounds_xy_m=(scene.grid_x_m, scene.grid_y_m),
            altitude_range_m=scene.waypoint_altitude_m,
            n_waypoints=self.n_waypoints,
            n_particles=self.n_particles,
            aims_xy_m=aims,
            aim_radius_m=self.aim_radius_m,
        )

    def _visibility(self, belief: SceneBelief, particles: np.ndarray,
                    start_poses: np.ndarray | None, n_cells: int) -> np.ndarray | None:
        """(K, W, P, N) visibility of every scout's candidate particles (K, W, P, 5), in one
        call for all scouts; with ``leg_views``, united with each scout's leg there."""
        if not self.objective.needs_visibility:  # a uniform draw: no view is rendered
            return None
        # the candidates are drawn in the belief's free space; an audit's truth may hold a
        # building there, where the scout would see nothing
        visibility = seen_from(belief, particles.reshape(-1, 5), n_cells)
        visibility = visibility.reshape(*particles.shape[:3], -1)
        n_scouts = len(particles)
        if self.leg_views and start_poses is not None:
            on_way = np.stack([
                leg_visibility(belief, start_poses[k], particles[k, :, 0], self.leg_views,
                               n_cells)
                for k in range(n_scouts)
            ])
            visibility = seen_by_either(visibility, on_way[:, :, None, :])
        return visibility

    def _pools(self, belief: SceneBelief, scene, weights: np.ndarray,
               rng: np.random.Generator, scored: bool) -> tuple[np.ndarray, np.ndarray] | None:
        """The rollout's candidates, ``horizon - 1`` fresh draws (D, W, P, 5) shared by all
        scouts and chains, and their own turns' visibility (D, W, P, N); None at horizon 1
        or for an objective that renders no view (no draw then: the run is as without)."""
        if self.horizon <= 1 or not scored:
            return None
        pools = np.stack([self._sample(belief, scene, weights, rng)
                          for _ in range(self.horizon - 1)])
        seen = seen_from(belief, pools.reshape(-1, 5), weights.shape[1])
        return pools, seen.reshape(*pools.shape[:3], -1)

    def _ahead(self, belief: SceneBelief, weights: np.ndarray, rng: np.random.Generator,
               waypoints: np.ndarray, views: np.ndarray, chosen_views: list[np.ndarray],
               pools: tuple[np.ndarray, np.ndarray],
               ahead_weights: list[np.ndarray] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """(W,) what the legs after each candidate add, and (W, P, 5) the pose particles
        of the rollout's first pick after each: a greedy rollout that, from the
        candidate's waypoint (W, 5), takes at each depth the pool candidate whose view
        (its turn, and its leg from the chain's last waypoint with ``leg_views``) adds the
        most to the views of the chain so far (``chosen_views``, then the candidate's
        particle-averaged ``views`` (W, N), then the rollout's), by the objective's
        :meth:`~activescout.planning.objectives.Objective.gain`, summed over the filters.

        Open loop: no outcome comes in between, and every view is scored against the
        same filters (exact for the joint information of stationary targets), or with
        ``ahead_weights`` each leg against the filters predicted to its time, the
        chain's earlier views counted as views of the same target (what they saw is
        still discounted, less so than it should be once the target has moved). The
        gains add up to the chain's total: the score of a candidate is its best rollout's."""
        pool_poses, pool_seen = pools
        n_cells = weights.shape[1]
        total = np.zeros(len(waypoints))
        picks = []  # (W,) per depth: the pool candidate each chain takes
        chains = [list(chosen_views) + [view] for view in views]
        at = waypoints
        per_leg = ahead_weights or [weights] * len(pool_poses)
        for poses, seen, leg_weights in zip(pool_poses, pool_seen, per_leg, strict=True):
            legs = (legs_visibility(belief, at, poses[:, 0], self.leg_views, n_cells)
                    if self.leg_views else None)
            picks.append(np.empty(len(chains), dtype=int))
            for c, chain in enumerate(chains):  # a chain's gains need its own views
                # (W', P, N): the pool's turns, with the legs there from this chain's end
                flown = seen if legs is None else seen_by_either(seen, legs[c][:, None, :])
                gain = self.objective.gain(
                    leg_weights, flown.reshape(-1, n_cells), np.array(chain),
                    self.detect_prob, self.false_alarm_prob, rng, cells_xy_m=self.cells_xy_m)
                gain = gain.reshape(*flown.shape[:2], -1).mean(axis=1).sum(axis=1)
                best = picks[-1][c] = int(np.argmax(gain))
                total[c] += gain[best]
                chain.append(flown[best].mean(axis=0))
            at = poses[picks[-1], 0]
        return total, pool_poses[0][picks[0]]

    def _score_and_choose(self, belief: SceneBelief, weights: np.ndarray,
                          rng: np.random.Generator, particles: np.ndarray,
                          visibility: np.ndarray | None,
                          chosen_views: list[np.ndarray],
                          pools: tuple[np.ndarray, np.ndarray] | None = None,
                          ahead_weights: list[np.ndarray] | None = None,
                          flight: FlightModel | None = None) -> Plan:
        """The plan of one scout's candidates (W', P, 5) with visibility (W', P, N):
        detection terms (the marginal gain over ``chosen_views``, (N,) each, if any),
        scene terms, with ``pools`` the rollout's gain after each (:meth:`_ahead`), with
        ``flight`` the cost of each in the targets' next move, scores and the choice."""
        n_waypoints = len(particles)
        if visibility is None:
            detection = np.zeros((n_waypoints * self.n_particles, len(weights)))
        else:
            flat_visibility = visibility.reshape(n_waypoints * self.n_particles, -1)
            detection = self.objective.gain(
                weights, flat_visibility, np.reshape(chosen_views, (-1, flat_visibility.shape[1])),
                self.detect_prob, self.false_alarm_prob, rng, cells_xy_m=self.cells_xy_m)
        detection = detection.reshape(n_waypoints, self.n_particles, -1).mean(axis=1)
        t1 = time.perf_counter()
        ahead = ahead_next = None
        if pools is not None and visibility is not None:
            ahead, ahead_next = self._ahead(
                belief, weights, rng, particles[:, 0], visibility.mean(axis=1),
                chosen_views, pools, ahead_weights)
        t2 = time.perf_counter()
        scene_terms = self._scene_terms(belief, particles.reshape(-1, 5))
        t3 = time.perf_counter()
        scores = self._scores(detection, scene_terms)
        if ahead is not None:
            scores = scores + self.lambda_ * ahead
        flight_terms = None
        if flight is not None and self.flight_weight and visibility is not None:
            flight_terms = flight_cost(
                weights, visibility.mean(axis=1),
                np.reshape(chosen_views, (-1, visibility.shape[-1])), flight,
                self.detect_prob, self.false_alarm_prob).sum(axis=1)
            scores = scores - self.lambda_ * self.flight_weight * flight_terms
        return Plan(particles, particles[:, 0], detection, scene_terms, scores,
                    self._choose(detection, scores, rng),
                    {"scene_scoring": t3 - t2, "ahead": t2 - t1}, ahead_terms=ahead,
                    ahead_next=ahead_next, flight_terms=flight_terms)

    def _choose(self, detection: np.ndarray, scores: np.ndarray,
                rng: np.random.Generator) -> int:
        if self.choice_rule == "reference-softmax":
            return int(reference_choice(detection, rng))
        return int(choose(scores, rng, rule=self.choice_rule, temperature=self.temperature))

    def _scene_terms(self, belief: SceneBelief, flat_poses: np.ndarray) -> dict[str, np.ndarray]:
        if not self.objective.scene_terms:  # the greedy baseline looks at targets only
            return {term: np.zeros(len(flat_poses) // self.n_particles) for term in SCENE_TERMS}
        per_pose = belief.scene_information(flat_poses)
        return {
            term: per_pose[term].reshape(-1, self.n_particles).mean(axis=1)
            for term in SCENE_TERMS
        }

    def _scores(self, detection: np.ndarray, scene_terms: dict[str, np.ndarray]) -> np.ndarray:
        scene = sum(scene_terms.values())
        return scene + self.lambda_ * detection.sum(axis=1)


def leg_visibility(belief: SceneBelief, start_pose: np.ndarray, waypoints: np.ndarray,
                   n_views: int, n_cells: int) -> np.ndarray:
    """(W, N) the visibility of every cell from ``n_views`` points evenly along the
    straight line from ``start_pose`` to each waypoint (W, 5), the union (noisy-or) of a
    full yaw turn at each: the leg as the reference camera sweep flies it, whose yaw
    covers the whole circle on the way. Points the belief calls occupied see nothing."""
    return legs_visibility(belief, np.asarray(start_pose)[None], waypoints, n_views,
                           n_cells)[0]


def legs_visibility(belief: SceneBelief, start_poses: np.ndarray, waypoints: np.ndarray,
                    n_views: int, n_cells: int) -> np.ndarray:
    """(S, W, N) :func:`leg_visibility` of the legs from each of ``start_poses`` (S, 5) to
    each waypoint (W, 5), all in one visibility call."""
    fractions = np.arange(1, n_views + 1) / (n_views + 1)
    start = np.asarray(start_poses, dtype=np.float64)[:, None, None, :]  # (S, 1, 1, 5)
    points = start + fractions[None, None, :, None] * (waypoints[None, :, None, :] - start)
    seen = seen_from(belief, points.reshape(-1, 5), n_cells)
    missed = (1.0 - seen).reshape(len(start_poses), len(waypoints), n_views, -1).prod(axis=2)
    return 1.0 - missed


def seen_by_either(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The visibility of two independent views together (noisy-or), broadcast."""
    return 1.0 - (1.0 - a) * (1.0 - b)


def seen_from(belief: SceneBelief, poses: np.ndarray, n_cells: int) -> np.ndarray:
    """(n, N) the belief's visibility over a full yaw turn at each pose (n, 5); a pose the
    belief calls occupied sees nothing (and is not rendered)."""
    free = np.asarray(belief.is_free(poses[:, :3]), dtype=bool)
    seen = np.zeros((len(poses), n_cells))
    if free.any():
        seen[free] = belief.visible_cells_turn(poses[free])
    return seen


def far_enough(waypoints: np.ndarray, taken: np.ndarray, separation_m: float) -> np.ndarray:
    """(W,) bool: the waypoints (W, >=3) at least ``separation_m`` (3-D distance) from
    every one of ``taken`` (T, >=3), those other scouts already chose (all True if none)."""
    taken = np.asarray(taken, dtype=float).reshape(-1, np.shape(waypoints)[-1])
    if not len(taken):
        return np.ones(len(waypoints), dtype=bool)
    gaps = np.linalg.norm(waypoints[:, None, :3] - taken[None, :, :3], axis=-1)
    return (gaps >= separation_m).all(axis=1)


def paths_apart(paths_m: np.ndarray, reserved_m: np.ndarray, separation_m: float) -> np.ndarray:
    """(C,) True for each path (C, T, 3) whose position at every time t keeps at least
    ``separation_m`` from every reserved path (R, T, 3) at the same t (time 0: the start).
    A pair that starts closer than that (the rule never brings two scouts there; a
    detour around a building in the simulator could) must not come closer than it
    starts. All True with no reserved path. One (C, R, T) array, no loop over times."""
    paths_m, reserved_m = np.asarray(paths_m, dtype=float), np.asarray(reserved_m, dtype=float)
    if not len(reserved_m):
        return np.ones(len(paths_m), dtype=bool)
    gaps = np.linalg.norm(paths_m[:, None] - reserved_m[None], axis=-1)  # (C, R, T)
    least = np.minimum(separation_m, gaps[..., :1]) - 1e-6
    return (gaps >= least).all(axis=(1, 2))


def _unscored(particles: np.ndarray, n_filters: int) -> Plan:
    """A plan of candidates (W, P, 5) none of which was admissible: none is scored."""
    n = len(particles)
    return Plan(particles, particles[:, 0], np.zeros((n, n_filters)),
                {term: np.full(n, np.nan) for term in SCENE_TERMS}, np.full(n, np.nan), -1)
