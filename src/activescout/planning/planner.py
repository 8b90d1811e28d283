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
from activescout.planning.objectives import (
    Objective,
    binary_entropy,
    detection_information,
    reference_choice,
)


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
    ) -> list[Plan]:
        """One plan per scout (in scout order), each as :meth:`plan` scores them.

        Every scout draws its own candidates; the visibility of all scouts' candidates is
        one batched call. The scouts then choose in ``order`` (default 0..K-1). A
        candidate waypoint closer than ``separation_m`` to a waypoint chosen by an earlier
        scout is dropped before scoring (:func:`far_enough`; if that drops them all, the
        one farthest from those waypoints is kept).

        ``joint="greedy"`` (sequential greedy): the first scout scores its candidates as a
        single scout does; scout j scores candidate c by the marginal gain of the joint
        observation, ``objective(chosen + c) - objective(chosen)``, where ``chosen`` are
        the (particle-averaged) views the scouts before it chose (:func:`joint_gain`).
        For ``mi`` and ``var`` the joint observation is every scout's own detect /
        no-detect outcome (conditionally independent given the target's cell), and the
        gain is exact; for the other objectives it is the noisy-or union of the views.
        The information of conditionally independent observations is monotone submodular
        in the set of views for a fixed filter (a view adds less to views that already
        cover its cells), and the greedy choice of a monotone submodular set function is
        within 1 - 1/e of the best joint choice (Nemhauser, Wolsey and Fisher, 1978), at
        K times the cost of one scout's scoring instead of W^K joint candidates. The
        scene term (NeRF beliefs) is each scout's own. ``joint="independent"``: every
        scout scores its candidates alone against the same filters (two scouts may pick
        the same view), the baseline the greedy rule must beat."""
        order = list(range(n_scouts)) if order is None else list(order)
        particles = np.stack([self._sample(belief, scene, rng) for _ in range(n_scouts)])
        t0 = time.perf_counter()
        visibility = self._visibility(belief, particles, start_poses, weights.shape[1])
        seconds = {"visibility": time.perf_counter() - t0, "scene_scoring": 0.0}
        plans: dict[int, Plan] = {}
        chosen_views: list[np.ndarray] = []  # (N,) each, greedy only
        for k in order:
            taken = np.array([plans[j].goal for j in plans]).reshape(-1, 5)
            keep = far_enough(particles[k, :, 0], taken, separation_m)
            if not keep.any():
                gaps = np.linalg.norm(particles[k, :, None, 0, :3] - taken[None, :, :3], axis=-1)
                keep[np.argmax(gaps.min(axis=1))] = True
            own = particles[k][keep]
            own_visibility = None if visibility is None else visibility[k][keep]
            plan = self._score_and_choose(belief, weights, rng, own, own_visibility,
                                          chosen_views if joint == "greedy" else [])
            plans[k] = plan
            seconds["scene_scoring"] += plan.seconds.pop("scene_scoring")
            if own_visibility is not None:
                chosen_views.append(own_visibility[plan.chosen].mean(axis=0))
        out = [plans[k] for k in range(n_scouts)]
        out[0].seconds = seconds  # the planning step's timings, once
        return out

    def _sample(self, belief: SceneBelief, scene, rng: np.random.Generator) -> np.ndarray:
        return sample_candidates(
            rng,
            belief,
            bounds_xy_m=(scene.grid_x_m, scene.grid_y_m),
            altitude_range_m=scene.waypoint_altitude_m,
            n_waypoints=self.n_waypoints,
            n_particles=self.n_particles,
        )

    def _visibility(self, belief: SceneBelief, particles: np.ndarray,
                    start_poses: np.ndarray | None, n_cells: int) -> np.ndarray | None:
        """(K, W, P, N) visibility of every scout's candidate particles (K, W, P, 5), in one
        call for all scouts; with ``leg_views``, united with each scout's leg there."""
        if not self.objective.needs_visibility:  # a uniform draw: no view is rendered
            return None
        n_scouts = len(particles)
        visibility = belief.visible_cells_turn(particles.reshape(-1, 5))
        visibility = visibility.reshape(n_scouts, self.n_waypoints, self.n_particles, -1)
        if self.leg_views and start_poses is not None:
            on_way = np.stack([
                leg_visibility(belief, start_poses[k], particles[k, :, 0], self.leg_views,
                               n_cells)
                for k in range(n_scouts)
            ])
            visibility = 1.0 - (1.0 - visibility) * (1.0 - on_way[:, :, None, :])
        return visibility

    def _score_and_choose(self, belief: SceneBelief, weights: np.ndarray,
                          rng: np.random.Generator, particles: np.ndarray,
                          visibility: np.ndarray | None,
                          chosen_views: list[np.ndarray]) -> Plan:
        """The plan of one scout's candidates (W', P, 5) with visibility (W', P, N):
        detection terms (the marginal gain over ``chosen_views``, (N,) each, if any),
        scene terms, scores and the choice."""
        n_waypoints = len(particles)
        if visibility is None:
            detection = np.zeros((n_waypoints * self.n_particles, len(weights)))
        else:
            flat_visibility = visibility.reshape(n_waypoints * self.n_particles, -1)
            if not chosen_views:
                detection = self._detection(weights, flat_visibility, rng)
            else:
                detection = joint_gain(self, weights, flat_visibility, np.array(chosen_views),
                                       rng)
        detection = detection.reshape(n_waypoints, self.n_particles, -1).mean(axis=1)
        t2 = time.perf_counter()
        scene_terms = self._scene_terms(belief, particles.reshape(-1, 5))
        t3 = time.perf_counter()
        scores = self._scores(detection, scene_terms)
        if self.choice_rule == "reference-softmax":
            chosen = reference_choice(detection, rng)
        else:
            chosen = choose(scores, rng, rule=self.choice_rule, temperature=self.temperature)
        return Plan(particles, particles[:, 0], detection, scene_terms, scores, int(chosen),
                    {"scene_scoring": t3 - t2})

    def _detection(self, weights: np.ndarray, visibility: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
        return self.objective.detection_terms(
            weights, visibility, self.detect_prob, self.false_alarm_prob, rng,
            cells_xy_m=self.cells_xy_m,
        )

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


def far_enough(waypoints: np.ndarray, taken: np.ndarray, separation_m: float) -> np.ndarray:
    """(W,) bool: the waypoints (W, >=3) at least ``separation_m`` (3-D distance) from
    every one of ``taken`` (T, >=3), those other scouts already chose (all True if none)."""
    taken = np.asarray(taken, dtype=float).reshape(-1, np.shape(waypoints)[-1])
    if not len(taken):
        return np.ones(len(waypoints), dtype=bool)
    gaps = np.linalg.norm(waypoints[:, None, :3] - taken[None, :, :3], axis=-1)
    return (gaps >= separation_m).all(axis=1)


def joint_gain(planner: ScoutPlanner, weights: np.ndarray, visibility: np.ndarray,
               chosen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(C, F) what each candidate view (visibility (C, N)) adds to the views ``chosen``
    (m, N) by the planner's objective: exact for ``mi`` and ``var``, whose joint
    observation is one detect / no-detect outcome per view; for the other objectives the
    objective of the noisy-or union of the views minus that of the chosen ones.

    The union is no stand-in for ``mi`` or ``var``: "detected by some scout" tells less
    than each scout's own outcome, and two views that together cover the whole filter
    leave that one outcome uninformative, so the union's gain of a complementary view can
    be negative (tests/test_scouts.py)."""
    probs = (planner.detect_prob, planner.false_alarm_prob)
    if planner.objective.name == "mi":
        return joint_information_gain(weights, visibility, chosen, *probs)
    if planner.objective.name == "var":
        return joint_variance_gain(weights, visibility, chosen, *probs, planner.cells_xy_m)
    union = 1.0 - (1.0 - visibility) * np.prod(1.0 - chosen, axis=0)[None]
    before = 1.0 - np.prod(1.0 - chosen, axis=0)[None]
    return planner._detection(weights, union, rng) - planner._detection(weights, before, rng)


def outcome_likelihoods(chosen_q: np.ndarray) -> np.ndarray:
    """(2^m, N) the probability of every joint detect / no-detect outcome of m views with
    per-cell detection probabilities ``chosen_q`` (m, N), given the target in each cell
    (the views' outcomes are independent given the cell)."""
    likelihoods = np.ones((1, chosen_q.shape[1]))
    for q in chosen_q:
        likelihoods = np.concatenate([likelihoods * q, likelihoods * (1.0 - q)])
    return likelihoods


def _split(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
           detect_prob: float, false_alarm_prob: float):
    """Per filter f, outcome o of the chosen views and candidate c: the filter's mass
    times the outcome's likelihood (F, M, N), P(o, z_c = 1) (F, M, C), P(o) (F, M) and the
    candidates' detection probabilities q (C, N)."""
    q = false_alarm_prob + (detect_prob - false_alarm_prob) * visibility
    masses = weights[:, None, :] * outcome_likelihoods(
        false_alarm_prob + (detect_prob - false_alarm_prob) * chosen)[None]
    f, m, n = masses.shape
    # one 2-D product, (C, N) @ (N, F M): numpy's BLAS takes this orientation ~15x faster
    # than (F M, N) @ q.T, whose right operand is a transposed view
    p_detect = (q @ masses.reshape(f * m, n).T).T.reshape(f, m, len(q))
    return masses, p_detect, masses.sum(axis=2), q


def joint_information_gain(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
                           detect_prob: float, false_alarm_prob: float) -> np.ndarray:
    """(C, F) nats: I(X; Z_chosen, z_c) - I(X; Z_chosen) for each candidate view c
    (visibility (C, N)) after the views ``chosen`` (m, N). The outcomes are independent
    given X, so H(Z | X) adds the candidate's own noise entropy ``sum_n w_n h(q_cn)``, and
    the gain is ``H(Z_chosen, z_c) - H(Z_chosen) - sum_n w_n h(q_cn)``; that last term is
    ``h(P(z_c = 1)) - I(X; z_c)`` of the single view
    (:func:`~activescout.planning.objectives.detection_information`, the same blocked
    products), which with no chosen view leaves exactly its information."""
    _, p_detect, p_outcome, _ = _split(weights, visibility, chosen, detect_prob,
                                       false_alarm_prob)
    p_miss = np.maximum(p_outcome[..., None] - p_detect, 0.0)
    joint_h = -(_xlogx(p_detect) + _xlogx(p_miss)).sum(axis=1)  # (F, C)
    chosen_h = -_xlogx(p_outcome).sum(axis=1)  # (F,)
    single = detection_information(weights, visibility, detect_prob, false_alarm_prob).T
    noise_h = binary_entropy(p_detect.sum(axis=1)) - single  # (F, C)
    return np.maximum(joint_h - chosen_h[:, None] - noise_h, 0.0).T  # >= 0: clip rounding


def joint_variance_gain(weights: np.ndarray, visibility: np.ndarray, chosen: np.ndarray,
                        detect_prob: float, false_alarm_prob: float,
                        cells_xy_m: np.ndarray) -> np.ndarray:
    """(C, F) m^2: the expected reduction of each filter's posterior variance by the
    outcomes of the chosen views (m, N) and candidate c (visibility (C, N)), minus that by
    the chosen views alone. By the law of total variance a set of outcomes o reduces it
    by ``sum_o |S_o - P_o mu|^2 / P_o`` (``P_o``: the outcome's probability, ``S_o``: its
    mass-weighted cell positions); with no chosen view this is
    :func:`~activescout.planning.objectives.expected_variance_reduction`."""
    masses, p_detect, p_outcome, q = _split(weights, visibility, chosen, detect_prob,
                                            false_alarm_prob)
    f, m, n = masses.shape
    mean_xy = weights @ cells_xy_m  # (F, 2)
    s_outcome = masses @ cells_xy_m  # (F, M, 2)
    s_detect = np.stack([(q @ (masses * cells_xy_m[:, d]).reshape(f * m, n).T).T.reshape(
        f, m, len(q)) for d in range(2)], axis=-1)
    before = _spread_of_means(s_outcome, p_outcome, mean_xy[:, None]).sum(axis=1)  # (F,)
    after = (_spread_of_means(s_detect, p_detect, mean_xy[:, None, None])
             + _spread_of_means(s_outcome[:, :, None] - s_detect,
                                p_outcome[..., None] - p_detect, mean_xy[:, None, None]))
    return np.maximum(after.sum(axis=1) - before[:, None], 0.0).T


def _spread_of_means(s: np.ndarray, p: np.ndarray, mean_xy: np.ndarray) -> np.ndarray:
    """``|S - P mu|^2 / P`` per outcome (0 where the outcome has no probability)."""
    squared = ((s - p[..., None] * mean_xy) ** 2).sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 1e-12, squared / p, 0.0)


def _xlogx(p: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p > 0.0, p * np.log(np.where(p > 0.0, p, 1.0)), 0.0)
