"""The scout's planner: candidate views scored by an objective over a belief, one chosen.

A scout policy is three swappable parts: the belief it plans with (known map or NeRF),
the objective (:data:`~activescout.planning.objectives.OBJECTIVES`: mutual information,
the greedy MAP baseline, a random draw, the reference code's scores) and the choice rule
(multinomial sampling, softmax, argmax). The names on the command line pick all three.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from activescout.belief.base import SCENE_TERMS, SceneBelief
from activescout.planning.candidates import sample_candidates
from activescout.planning.choose import choose
from activescout.planning.objectives import Objective, reference_choice


@dataclass
class Plan:
    """One planning step's candidates, their scores and the choice."""

    particles: np.ndarray  # (W, P, 5) pose particles around each waypoint
    waypoints: np.ndarray  # (W, 5) the waypoint each candidate flies to
    detection_terms: np.ndarray  # (W, F) per filter, averaged over the particles
    scene_terms: dict[str, np.ndarray]  # term -> (W,)
    scores: np.ndarray  # (W,) the objective
    chosen: int
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per part

    @property
    def goal(self) -> np.ndarray:
        return self.waypoints[self.chosen]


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
    # (N, 2) filter cell centres, for objectives that measure distances (``var``)
    cells_xy_m: np.ndarray | None = None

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
        particles = sample_candidates(
            rng,
            belief,
            bounds_xy_m=(scene.grid_x_m, scene.grid_y_m),
            altitude_range_m=scene.waypoint_altitude_m,
            n_waypoints=self.n_waypoints,
            n_particles=self.n_particles,
        )
        flat = particles.reshape(-1, 5)
        t0 = time.perf_counter()
        if self.objective.needs_visibility:
            visibility = belief.visible_cells_turn(flat)
            if self.leg_views and start_pose is not None:
                on_way = leg_visibility(belief, start_pose, particles[:, 0], self.leg_views,
                                        weights.shape[1])
                visibility = 1.0 - (1.0 - visibility) * np.repeat(
                    1.0 - on_way, self.n_particles, axis=0)
            t1 = time.perf_counter()
            detection = self.objective.detection_terms(
                weights, visibility, self.detect_prob, self.false_alarm_prob, rng,
                cells_xy_m=self.cells_xy_m,
            )
        else:  # a uniform draw: no view is rendered
            t1 = time.perf_counter()
            detection = np.zeros((len(flat), len(weights)))
        detection = detection.reshape(self.n_waypoints, self.n_particles, -1).mean(axis=1)
        t2 = time.perf_counter()
        scene_terms = self._scene_terms(belief, flat)
        t3 = time.perf_counter()
        scores = self._scores(detection, scene_terms)
        if self.choice_rule == "reference-softmax":
            chosen = reference_choice(detection, rng)
        else:
            chosen = choose(scores, rng, rule=self.choice_rule, temperature=self.temperature)
        seconds = {"visibility": t1 - t0, "scene_scoring": t3 - t2}
        return Plan(particles, particles[:, 0], detection, scene_terms, scores, int(chosen),
                    seconds)

    def _scene_terms(self, belief: SceneBelief, flat_poses: np.ndarray) -> dict[str, np.ndarray]:
        if not self.objective.scene_terms:  # the greedy baseline looks at targets only
            return {term: np.zeros(self.n_waypoints) for term in SCENE_TERMS}
        per_pose = belief.scene_information(flat_poses)
        return {
            term: per_pose[term].reshape(self.n_waypoints, self.n_particles).mean(axis=1)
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
    fractions = np.arange(1, n_views + 1) / (n_views + 1)
    start = np.asarray(start_pose, dtype=np.float64)
    points = start + fractions[None, :, None] * (waypoints[:, None, :] - start)  # (W, L, 5)
    flat = points.reshape(-1, 5)
    free = np.asarray(belief.is_free(flat[:, :3]), dtype=bool)
    seen = np.zeros((len(flat), n_cells))
    if free.any():
        seen[free] = belief.visible_cells_turn(flat[free])
    missed = (1.0 - seen).reshape(len(waypoints), n_views, -1).prod(axis=1)
    return 1.0 - missed
