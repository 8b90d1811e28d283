"""Several scouts (``scouts`` = K): their survey starts, joint planning by sequential
greedy, their separation, one filter bank for all views, and what a run records."""

import json
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from activescout.belief.base import SCENE_TERMS
from activescout.episode.config import EpisodeConfig
from activescout.episode.runner import run_episode
from activescout.episode.scouts import survey_starts
from activescout.errors import UserError
from activescout.planning.objectives import (
    OBJECTIVES,
    detection_information,
    expected_error_reduction,
    expected_variance_reduction,
    joint_information_gain,
    joint_variance_gain,
)
from activescout.planning.planner import ScoutPlanner, far_enough, paths_apart
from activescout.planning.trajectory import Trajectory, nominal_legs, plan_trajectory
from activescout.recording.mcap_log import read_log
from activescout.recording.topics import CAMERA_RGB, GOAL, extra_scout

PD, PF = 0.95, 1e-3


# -- configuration and bad input ----------------------------------------------------------
@pytest.mark.parametrize("changes, message", [
    (dict(scouts=0), "--scouts must be positive, got 0"),
    (dict(scouts=-2), "--scouts must be positive, got -2"),
    (dict(joint="together"), "unknown --joint 'together'"),
    (dict(scout_separation_m=-1.0), "--scout-separation-m must be >= 0"),
    (dict(scouts=2, pretrain_steps=2), "--pretrain-steps flies one scout"),
])
def test_bad_scout_settings_are_refused(changes, message):
    with pytest.raises(UserError, match=message):
        EpisodeConfig(**changes)


@pytest.mark.parametrize("args, message", [
    (["--scouts", "0"], "--scouts must be positive, got 0"),
    (["--scouts", "-1"], "--scouts must be positive, got -1"),
    (["--joint", "together"], "unknown --joint 'together'"),
])
def test_cli_refuses_bad_scout_counts_before_the_run_folder(monkeypatch, cli, tmp_path, args,
                                                             message):
    monkeypatch.chdir(tmp_path)
    code, err = cli("run", "--policy", "gt-mi", "--run-dir", "run", *args)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("value", ["1.5", "abc"])
def test_cli_refuses_a_count_that_is_no_integer(monkeypatch, cli, tmp_path, value):
    monkeypatch.chdir(tmp_path)
    code, err = cli("run", "--policy", "gt-mi", "--run-dir", "run", "--scouts", value)
    assert code == 2 and list(tmp_path.iterdir()) == []
    assert err == [f"error: --scouts must be a whole number, got '{value}'"]


def test_more_scouts_than_separated_starts_is_refused_without_a_run_folder(
        tmp_path, small_city, tiny_config):
    config = tiny_config.override(scouts=8, scout_separation_m=150.0)  # a 100 m circle
    with pytest.raises(UserError, match="--scouts 8: only survey starts"):
        run_episode(config, tmp_path / "run", city=small_city)
    assert not (tmp_path / "run").exists()


def test_the_runner_hands_the_survey_starts_it_checked_to_the_episode(
        monkeypatch, tmp_path, small_city, tiny_config):
    """One survey_starts per run: the runner's check before the folder is what the
    episode flies (its run stubbed: only the starts it was given matter here)."""
    from activescout.episode import loop, runner, scouts

    calls, flown = [], []

    def counted(*args):
        calls.append(args)
        return scouts.survey_starts(*args)

    monkeypatch.setattr(runner, "survey_starts", counted)
    monkeypatch.setattr(loop, "survey_starts", counted)
    monkeypatch.setattr(loop.Episode, "run", lambda episode: flown.append(episode.starts_m))
    config = tiny_config.override(scouts=3)
    run_episode(config, tmp_path / "run", city=small_city)
    assert len(calls) == 1
    expected = scouts.survey_starts(small_city.scene, small_city, 3, config.scout_separation_m)
    np.testing.assert_array_equal(flown[0], expected)


def test_survey_starts_are_free_distinct_and_one_scout_starts_at_the_scene_start(small_city):
    scene = small_city.scene
    one = survey_starts(scene, small_city, 1, 30.0)
    assert one.shape == (1, 3)
    assert one[0] == pytest.approx([*scene.start_m[:2], scene.survey_altitude_m])
    starts = survey_starts(scene, small_city, 5, 30.0)
    assert small_city.is_free(starts).all()
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1)[np.triu_indices(5, 1)]
    assert gaps.min() >= 30.0
    (x0, x1), (y0, y1) = scene.grid_x_m, scene.grid_y_m
    assert ((starts[:, 0] > x0) & (starts[:, 0] < x1)
            & (starts[:, 1] > y0) & (starts[:, 1] < y1)).all()


# -- the joint objective ------------------------------------------------------------------
def _problem(seed=0, n=40, f=3, c=6):
    rng = np.random.default_rng(seed)
    weights = rng.random((f, n)) ** 3
    weights /= weights.sum(axis=1, keepdims=True)
    visibility = (rng.random((c, n)) > 0.6).astype(float)
    return weights, visibility, rng.normal(0.0, 100.0, (n, 2))


def _q(visibility):
    return PF + (PD - PF) * visibility


def test_joint_gains_with_no_chosen_view_are_the_single_view_objectives():
    weights, visibility, xy = _problem()
    none = np.zeros((0, weights.shape[1]))
    np.testing.assert_allclose(joint_information_gain(weights, visibility, none, PD, PF),
                               detection_information(weights, visibility, PD, PF), atol=1e-12)
    np.testing.assert_allclose(joint_variance_gain(weights, visibility, none, PD, PF, xy),
                               expected_variance_reduction(weights, visibility, PD, PF, xy),
                               rtol=1e-9, atol=1e-6)


def _brute_force(weights, qs, xy):
    """MI (nats) and variance reduction (m^2) of the joint outcome of views qs (m, N),
    summed over every outcome, per filter."""
    m = len(qs)
    info, var = np.zeros(len(weights)), np.zeros(len(weights))
    noise = -(qs * np.log(qs) + (1 - qs) * np.log(1 - qs)).sum(axis=0)
    for f, w in enumerate(weights):
        mean = w @ xy
        for outcome in np.ndindex(*(2,) * m):
            lik = np.prod([q if z else 1 - q for q, z in zip(qs, outcome, strict=True)], axis=0)
            p = (w * lik).sum()
            info[f] -= p * np.log(p)
            var[f] += ((w * lik) @ xy - p * mean) @ ((w * lik) @ xy - p * mean) / p
        info[f] -= w @ noise
    return info, var


def test_joint_gains_are_the_chain_rule_of_the_brute_force_joint_objective():
    weights, visibility, xy = _problem(seed=3, c=3)
    q = _q(visibility)
    info_2, var_2 = _brute_force(weights, q[:2], xy)
    info_3, var_3 = _brute_force(weights, q, xy)
    v = visibility
    np.testing.assert_allclose(joint_information_gain(weights, v[2:], v[:2], PD, PF)[0],
                               info_3 - info_2, rtol=1e-9)
    np.testing.assert_allclose(joint_variance_gain(weights, v[2:], v[:2], PD, PF, xy)[0],
                               var_3 - var_2, rtol=1e-7)


def test_joint_error_gain_is_the_chain_rule_of_the_brute_force_joint_error():
    weights, visibility, xy = _problem(seed=4, c=3)
    q = _q(visibility)

    def joint_error(qs):  # expected distance to the posterior mean over every outcome
        total = np.zeros(len(weights))
        for f, w in enumerate(weights):
            for outcome in np.ndindex(*(2,) * len(qs)):
                mass = w * np.prod([q if z else 1 - q for q, z in zip(qs, outcome, strict=True)],
                                   axis=0)
                mean = mass @ xy / mass.sum()
                total[f] += mass @ np.linalg.norm(xy - mean, axis=1)
        return total

    gain = OBJECTIVES["err"].gain(weights, visibility[2:], visibility[:2], PD, PF, None,
                                  cells_xy_m=xy)[0]
    np.testing.assert_allclose(gain, joint_error(q[:2]) - joint_error(q), rtol=1e-9)
    none = np.zeros((0, weights.shape[1]))
    np.testing.assert_allclose(
        OBJECTIVES["err"].gain(weights, visibility, none, PD, PF, None, cells_xy_m=xy),
        expected_error_reduction(weights, visibility, PD, PF, xy))


def test_information_of_views_is_submodular_and_a_second_look_elsewhere_pays_more():
    weights = np.full((1, 8), 1 / 8)
    first, same, other = (np.repeat(np.eye(4)[i], 2)[None] for i in (0, 0, 1))
    alone = detection_information(weights, other, PD, PF)[0, 0]
    after_same = joint_information_gain(weights, same, first, PD, PF)[0, 0]
    after_other = joint_information_gain(weights, other, first, PD, PF)[0, 0]
    assert 0 < after_same < after_other < alone  # monotone, diminishing returns


def test_the_union_outcome_is_no_stand_in_for_the_scouts_own_outcomes():
    """Two views that cover the whole filter: "detected by some scout" tells nothing of
    where the target is, each scout's own outcome tells which half."""
    weights = np.full((1, 4), 0.25)
    left, right = np.array([[1.0, 1, 0, 0]]), np.array([[0.0, 0, 1, 1]])
    assert joint_information_gain(weights, right, left, PD, PF)[0, 0] > 0.05
    union = detection_information(weights, np.ones((1, 4)), PD, PF)[0, 0]
    assert union - detection_information(weights, left, PD, PF)[0, 0] < 0


# -- the joint planner ------------------------------------------------------------------
class QuarterBelief:
    """A known map of 8 cells where a view sees the 2 cells of its quarter of x."""

    needs_images = False

    def is_free(self, points):
        return np.ones(np.shape(points)[:-1], dtype=bool)

    def visible_cells_turn(self, poses):
        return np.repeat(np.eye(4)[_quarter(np.asarray(poses)[:, 0])], 2, axis=1)


    def scene_information(self, poses):
        return {term: np.zeros(len(poses)) for term in SCENE_TERMS}


def _quarter(x_m):
    return np.clip(((np.asarray(x_m) + 100.0) // 50.0).astype(int), 0, 3)


SCENE = SimpleNamespace(grid_x_m=(-100.0, 100.0), grid_y_m=(-100.0, 100.0),
                        waypoint_altitude_m=(50.0, 60.0))


def _planner(objective="mi", **options):
    xy = np.column_stack([np.linspace(-90, 90, 8), np.zeros(8)])
    return ScoutPlanner(objective=OBJECTIVES[objective], lambda_=1.0, choice_rule="argmax",
                        detect_prob=PD, false_alarm_prob=PF, n_waypoints=20, n_particles=1,
                        cells_xy_m=xy, **options)


@pytest.mark.parametrize("objective", ["mi", "var", "map"])
def test_greedy_scouts_split_the_filter_and_independent_ones_need_not(objective):
    belief, weights = QuarterBelief(), np.full((1, 8), 1 / 8)
    sides = {}
    for joint in ("greedy", "independent"):
        sides[joint] = []
        for seed in range(12):
            plans = _planner(objective).plan_joint(belief, weights, SCENE,
                                                   np.random.default_rng(seed), 2, joint=joint)
            sides[joint].append(_quarter(plans[0].goal[0]) != _quarter(plans[1].goal[0]))
    assert all(sides["greedy"])
    assert not all(sides["independent"])


def test_the_first_scout_of_a_joint_plan_plans_as_a_single_scout():
    belief, weights = QuarterBelief(), np.array([[0.5, 0.2, 0.1, 0.1, 0.05, 0.05, 0.0, 0.0]])
    alone = _planner().plan(belief, weights, SCENE, np.random.default_rng(4))
    joint = _planner().plan_joint(belief, weights, SCENE, np.random.default_rng(4), 1)[0]
    np.testing.assert_array_equal(alone.scores, joint.scores)
    assert alone.chosen == joint.chosen


@pytest.mark.parametrize("joint", ["greedy", "independent"])
def test_chosen_waypoints_keep_the_separation_and_violating_candidates_are_dropped(joint):
    belief, weights = QuarterBelief(), np.full((1, 8), 1 / 8)
    for seed in range(8):
        plans = _planner().plan_joint(belief, weights, SCENE, np.random.default_rng(seed), 3,
                                      order=[2, 0, 1], joint=joint, separation_m=60.0)
        goals = np.array([p.goal for p in plans])
        gaps = np.linalg.norm(goals[:, None, :3] - goals[None, :, :3], axis=-1)
        assert gaps[np.triu_indices(3, 1)].min() >= 60.0
        assert len(plans[2].waypoints) == 20  # first in the order: nothing to keep clear of
        # the last in the order scored only candidates clear of the two before it
        assert far_enough(plans[1].waypoints, goals[[2, 0]], 60.0).all()


def test_joint_gains_are_the_objectives_and_the_planner_only_orchestrates():
    """Scout j's detection terms are Objective.gain of its views given the earlier
    scouts' chosen view, whatever the objective (exact for mi, union for map)."""
    belief, weights = QuarterBelief(), np.array([[0.3, 0.2, 0.1, 0.1, 0.1, 0.1, 0.05, 0.05]])
    for name in ("mi", "var", "map"):
        planner = _planner(name)
        plans = planner.plan_joint(belief, weights, SCENE, np.random.default_rng(1), 2)
        first = belief.visible_cells_turn(plans[0].goal[None])
        own = belief.visible_cells_turn(plans[1].waypoints)
        expected = OBJECTIVES[name].gain(weights, own, first, PD, PF, None,
                                         cells_xy_m=planner.cells_xy_m)
        np.testing.assert_allclose(plans[1].detection_terms, expected, atol=1e-12)
    union = OBJECTIVES["map"].gain(weights, own, first, PD, PF, None)
    both = 1.0 - (1.0 - own) * (1.0 - first)
    np.testing.assert_allclose(union, PD * (both - first) @ weights.T, atol=1e-12)


# -- paths that do not cross ------------------------------------------------------------
def test_nominal_legs_are_where_a_straight_min_snap_leg_puts_the_scout():
    class Open:
        def is_free(self, points):
            return np.ones(np.shape(points)[:-1], dtype=bool)

    start, goal = np.array([0.0, 0, 50, 0, -30]), np.array([120.0, 40, 55, 90, -30])
    flown = plan_trajectory(start, goal, Open(), n_steps=30, turn_steps=10)
    assert flown.method == "minsnap"
    np.testing.assert_allclose(nominal_legs(start[:3], goal[None, :3], 30, 10)[0],
                               flown.poses[:, :3], atol=1e-6)


def test_paths_apart_is_the_time_synchronous_distance():
    t = np.linspace(0.0, 1.0, 11)[:, None]
    along_x = np.hstack([-100 + 200 * t, 0 * t, 50 + 0 * t])[None]  # (1, 11, 3)
    # the same line 100 m behind in time never comes within 20 m at the same time,
    # though it passes every point of the first
    behind = np.hstack([-200 + 200 * t, 0 * t, 50 + 0 * t])[None]
    across_y = np.hstack([0 * t, -100 + 200 * t, 50 + 0 * t])[None]  # meets it at t = 0.5
    late_y = np.hstack([0 * t, -160 + 200 * t, 50 + 0 * t])[None]  # 60 m short of it then
    assert paths_apart(np.concatenate([behind, across_y, late_y]), along_x, 20.0).tolist() == [
        True, False, True]
    assert paths_apart(across_y, np.zeros((0, 11, 3)), 1e9).all()
    # a pair that starts closer than the separation may not come closer, may hold
    near = along_x + np.array([0.0, 5.0, 0.0])
    assert paths_apart(near, along_x, 20.0).all()
    assert not paths_apart(near - np.array([0.0, 1.0, 0.0]) * t[None], along_x, 20.0).any()


class CrossingBelief(QuarterBelief):
    """Scout 0 flies +x along y = 0; a scout 100 m south either crosses that leg or stays
    south. A view from north of y = 50 m sees half the map, one from the south a quarter."""

    def visible_cells_turn(self, poses):
        poses = np.asarray(poses)
        seen = np.zeros((len(poses), 8))
        seen[:, :2] = 1.0
        seen[poses[:, 1] > 50.0, 2:6] = 1.0
        return seen


STARTS = np.array([[-100.0, 0, 50, 0, 0], [0.0, -100, 50, 0, 0]])


def _two_scouts(monkeypatch, second_waypoints, **options):
    """A two-candidate planner whose scout 0 can only fly to (100, 0) and scout 1 to
    ``second_waypoints`` (2, 3) (one particle each)."""
    draws = iter([np.array([[[100.0, 0, 50, 0, 0]]] * 2),
                  np.column_stack([second_waypoints, np.zeros((2, 2))])[:, None]])
    monkeypatch.setattr("activescout.planning.planner.sample_candidates",
                        lambda *_, **__: next(draws))
    return ScoutPlanner(**{**_planner("map").__dict__, "n_waypoints": 2, **options})


def test_a_candidate_whose_leg_crosses_an_earlier_scouts_leg_is_rejected(monkeypatch):
    belief, weights = CrossingBelief(), np.full((1, 8), 1 / 8)
    crossing, south = [0.0, 100, 50], [60.0, -100, 50]
    plans = _two_scouts(monkeypatch, [crossing, south]).plan_joint(
        belief, weights, SCENE, np.random.default_rng(0), 2, start_poses=STARTS,
        separation_m=30.0)
    assert plans[0].goal[:3].tolist() == [100.0, 0, 50]
    # the crossing waypoint is 100 m from scout 0's: only its leg is in the way
    assert far_enough(np.array([crossing]), plans[0].goal[None, :3], 30.0).all()
    assert len(plans[1].waypoints) == 1  # the crossing one is dropped before scoring
    assert plans[1].goal[:3].tolist() == south
    legs = np.stack([np.vstack([s[:3], p.positions_m]) for s, p in zip(STARTS, plans,
                                                                      strict=True)])
    assert np.linalg.norm(legs[0] - legs[1], axis=-1).min() >= 30.0
    # without a separation the crossing view, which sees more, is taken
    free = _two_scouts(monkeypatch, [crossing, south]).plan_joint(
        belief, weights, SCENE, np.random.default_rng(0), 2, start_poses=STARTS)
    assert free[1].goal[:3].tolist() == crossing


def test_a_scout_with_no_admissible_candidate_holds_its_pose(monkeypatch):
    belief, weights = CrossingBelief(), np.full((1, 8), 1 / 8)
    plans = _two_scouts(monkeypatch, [[0.0, 100, 50], [10.0, 90, 50]]).plan_joint(
        belief, weights, SCENE, np.random.default_rng(0), 2, start_poses=STARTS,
        separation_m=30.0)  # both cross scout 0's leg
    assert plans[1].held and plans[1].chosen == -1 and np.isnan(plans[1].chosen_score)
    np.testing.assert_array_equal(plans[1].goal, STARTS[1])
    assert plans[1].trajectory.method == "hold"
    assert (plans[1].trajectory.poses == STARTS[1]).all()


def test_the_first_scout_keeps_clear_of_where_a_later_one_may_hold(monkeypatch):
    belief, weights = CrossingBelief(), np.full((1, 8), 1 / 8)
    starts = STARTS.copy()
    starts[1, :3] = [0.0, 10.0, 50.0]  # on scout 0's only leg
    plans = _two_scouts(monkeypatch, [[0.0, 100, 50], [10.0, 90, 50]]).plan_joint(
        belief, weights, SCENE, np.random.default_rng(0), 2, start_poses=starts,
        separation_m=30.0)
    assert plans[0].held  # its one leg passes 10 m from scout 1's start


def test_a_flown_leg_that_detours_into_the_way_is_dropped_and_the_choice_drawn_again(
        monkeypatch):
    belief, weights = CrossingBelief(), np.full((1, 8), 1 / 8)
    east, west = [60.0, -100, 50], [-60.0, -100, 50]

    def flown(_k, start, goal):
        """The straight leg, but the one to the east swings 100 m north on the way."""
        xyz = nominal_legs(start[:3], goal[None, :3], 30, 10)[0]
        if goal[0] == east[0]:
            xyz = xyz + np.outer(np.sin(np.linspace(0.0, np.pi, 30)), [0.0, 100.0, 0.0])
        return Trajectory(np.column_stack([xyz, np.zeros((30, 2))]))

    rejected = []
    for seed in range(6):
        plans = _two_scouts(monkeypatch, [east, west], choice_rule="proportional").plan_joint(
            belief, weights, SCENE, np.random.default_rng(seed), 2, start_poses=STARTS,
            separation_m=30.0, trajectory_for=flown)
        assert plans[1].goal[:3].tolist() == west and not plans[1].held
        assert len(plans[1].waypoints) == 2  # both straight legs were admissible
        rejected.append(plans[1].rejected)
    assert set(rejected) == {0, 1}  # drawn east (then dropped) or west first


def test_far_enough_measures_3d_distance_to_every_taken_waypoint():
    waypoints = np.array([[0.0, 0, 0, 0, 0], [30, 0, 0, 0, 0], [0, 0, 40, 0, 0]])
    taken = np.array([[0.0, 0, 10, 0, 0]])
    assert far_enough(waypoints, taken, 30.0).tolist() == [False, True, True]
    assert far_enough(waypoints, np.zeros((0, 5)), 1e9).all()


# -- episodes -------------------------------------------------------------------------------
def _metrics(path):
    table = pd.read_csv(path / "metrics.csv")
    return table.drop(columns=[c for c in table.columns if c.startswith("time_")])


@pytest.mark.slow
def test_one_scout_is_todays_run_whatever_the_joint_settings(tmp_path, small_city, tiny_config):
    base = tiny_config.override(planning_steps=2, record_images=False)
    assert base.scouts == 1 and EpisodeConfig(scouts=1) == EpisodeConfig()
    run_episode(base, tmp_path / "default", city=small_city)
    run_episode(base.override(scouts=1, joint="independent", scout_separation_m=500.0),
                tmp_path / "one", city=small_city)
    default, one = _metrics(tmp_path / "default"), _metrics(tmp_path / "one")
    pd.testing.assert_frame_equal(default, one)
    assert "x_m_1" not in default.columns


@pytest.mark.slow
def test_three_scouts_share_one_filter_bank_and_record_every_pose(tmp_path, small_city,
                                                                  tiny_config):
    base = tiny_config.override(planning_steps=2, record_images=False)
    run_episode(base, tmp_path / "one", city=small_city)
    summary = run_episode(base.override(scouts=3), tmp_path / "three", city=small_city)
    assert summary["status"] == "complete"
    one, three = _metrics(tmp_path / "one"), _metrics(tmp_path / "three")
    # scout 0 flies the same survey; the others' views only add seen cells
    survey = three["phase"] == "survey"
    pd.testing.assert_frame_equal(one.loc[survey, ["x_m", "y_m", "z_m", "yaw_deg"]],
                                  three.loc[survey, ["x_m", "y_m", "z_m", "yaw_deg"]])
    assert (three.loc[survey, "seen_fraction"] >= one.loc[survey, "seen_fraction"]).all()
    assert three.loc[survey, "seen_fraction"].iloc[-1] > one.loc[survey, "seen_fraction"].iloc[-1]
    positions = np.stack([three[[f"x_m{s}", f"y_m{s}", f"z_m{s}"]].to_numpy()
                          for s in ("", "_1", "_2")], axis=1)  # (steps, 3, 3)
    assert not small_city.inside_building(positions.reshape(-1, 3)).any()
    # the paths keep the separation at every control step (time-synchronous)
    gaps = np.linalg.norm(positions[:, :, None] - positions[:, None], axis=-1)
    assert gaps[:, *np.triu_indices(3, 1)].min() >= base.scout_separation_m - 1e-6
    planning = pd.read_csv(tmp_path / "three" / "planning.csv")
    assert sorted(planning["scout"].unique()) == [0, 1, 2]
    assert planning.groupby(["planning_step", "scout"])["chosen"].sum().le(1).all()
    assert (pd.read_csv(tmp_path / "one" / "planning.csv")["scout"] == 0).all()
    messages, complete = read_log(tmp_path / "three" / "episode.mcap")
    counts = Counter(topic for topic, *_ in messages)
    assert complete
    for k in (1, 2):
        assert counts[extra_scout(k, "pose")] == base.total_steps
        assert counts[extra_scout(k, "goal")] == base.planning_steps
    goals = {}
    for topic, step, message in messages:
        if topic in (GOAL, extra_scout(1, "goal"), extra_scout(2, "goal")):
            goals.setdefault(step, []).append(np.frombuffer(message.data, np.float32)[:3])
    for step_goals in goals.values():
        g = np.array(step_goals)
        gaps = np.linalg.norm(g[:, None] - g[None], axis=-1)[np.triu_indices(3, 1)]
        assert gaps.min() >= base.scout_separation_m - 1e-3


# -- sweeps -------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_sweep_varies_the_number_of_scouts(monkeypatch, tmp_path):
    from conftest import SHORT_EPISODE, TINY_EPISODE
    from typer.testing import CliRunner

    from activescout.cli.main import app
    from activescout.maps import save_city
    from activescout.maps.store import MAPS_ENV
    from activescout.maps.synthetic import box_city

    save_city(box_city([(-60, -60, -20, 60, 40), (40, -100, 100, -40, 30)], name="tiny"),
              tmp_path / "maps" / "tiny")
    monkeypatch.setenv(MAPS_ENV, str(tmp_path / "maps"))
    settings = {**{k: v for k, v in TINY_EPISODE.items() if k not in ("map", "policy")},
                **SHORT_EPISODE, "record_images": "false"}
    path = tmp_path / "sweep.toml"
    path.write_text('maps = ["tiny"]\npolicies = ["gt-mi"]\nseeds = [3]\n[settings]\n'
                    + "".join(f"{k} = {v}\n" for k, v in settings.items())
                    + "[vary]\nscouts = [1]\n")
    out = tmp_path / "sweep"
    # the flag replaces the file's vary.scouts
    result = CliRunner().invoke(app, ["sweep", "--file", str(path), "--set", "joint=greedy",
                                      "--vary", "scouts=1,2", "--executor", "inline",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    folders = sorted(p for p in out.iterdir() if (p / "metrics.csv").is_file())
    assert len(folders) == 2
    assert [f.name.split("-")[-2] for f in folders] == ["scouts1", "scouts2"]
    varied = pd.read_csv(out / "report" / "varied.csv")
    assert varied[["joint", "scouts"]].values.tolist() == [["greedy", 1], ["greedy", 2]]
    assert (out / "report" / "te_vs_scouts.png").is_file()
    columns = {len(pd.read_csv(f / "metrics.csv").filter(like="x_m").columns) for f in folders}
    assert columns == {1, 2}  # x_m, and x_m + x_m_1


def test_legs_that_pass_closer_than_the_separation_are_warned_about():
    from activescout.episode.loop import Episode

    warnings = []
    episode = SimpleNamespace(
        config=EpisodeConfig(policy="gt-mi", scouts=2), state=SimpleNamespace(step=7),
        recorder=SimpleNamespace(warn=lambda s, m: warnings.append((s, m))))
    apart = np.zeros((4, 2, 5))
    apart[:, 1, 0] = 100.0
    Episode._warn_close_legs(episode, apart)
    assert warnings == []
    crossing = apart.copy()
    crossing[:, 1, 0] = [100.0, 50.0, 10.0, -50.0]  # 10 m from scout 0 at the third step
    Episode._warn_close_legs(episode, crossing)
    assert len(warnings) == 1 and warnings[0][0] == 7 and "10.0 m apart" in warnings[0][1]


@pytest.mark.slow
def test_one_nerf_ensemble_learns_from_every_scouts_images(tmp_path, small_city, tiny_config):
    import torch

    torch.set_num_threads(1)
    config = tiny_config.override(policy="nerf-mi", nerf_profile="tiny", nerf_steps=10,
                                  scoring_px=6, nerf_render_px=16, planning_steps=1, scouts=2,
                                  record_images=False)
    summary = run_episode(config, tmp_path / "run", city=small_city)
    assert summary["status"] == "complete"
    metrics = pd.read_csv(tmp_path / "run" / "metrics.csv")
    images = metrics["belief_images"].dropna().tolist()
    assert images == [2 * config.survey_images]  # both scouts' survey views, at the plan


@pytest.mark.slow
def test_every_scouts_camera_is_recorded_under_its_own_topics(tmp_path, small_city,
                                                              tiny_config):
    config = tiny_config.override(planning_steps=1, scouts=2)
    run_episode(config, tmp_path / "run", city=small_city)
    messages, _ = read_log(tmp_path / "run" / "episode.mcap")
    counts = Counter(topic for topic, *_ in messages)
    for name in ("camera/rgb", "camera/depth", "pose"):
        assert counts[extra_scout(1, name)] == config.total_steps, name
    assert counts[CAMERA_RGB] == config.total_steps
    first = [m for t, _, m in messages if t in (CAMERA_RGB, extra_scout(1, "camera/rgb"))][:2]
    assert first[0].data != first[1].data  # two cameras, two views


@pytest.mark.slow
def test_the_live_view_shows_every_scouts_pose_and_path(tmp_path, small_city, tiny_config,
                                                        monkeypatch):
    import rerun as rr
    from rerun.chunk import RrdReader

    from activescout.camera import Intrinsics
    from activescout.episode import runner
    from activescout.recording.sink import TeeRecorder
    from activescout.recording.topics import SCOUT_POSE, TRAJECTORY
    from activescout.report.live import RerunLiveSink

    stream = rr.RecordingStream("activescout-test", recording_id="live-scouts")
    stream.save(tmp_path / "live.rrd")
    sink = RerunLiveSink(small_city, Intrinsics(64, 64, 90.0), stream=stream)
    original = runner.EpisodeRecorder
    monkeypatch.setattr(
        runner, "EpisodeRecorder", lambda *a, **k: TeeRecorder(original(*a, **k), sink))
    config = tiny_config.override(planning_steps=1, scouts=3, record_images=False)
    runner.run_episode(config, tmp_path / "run", city=small_city)
    stream.flush()
    stream.disconnect()
    entities = set(RrdReader(tmp_path / "live.rrd").stream().collect().schema().entity_paths())
    assert {SCOUT_POSE, TRAJECTORY} <= entities
    for k in (1, 2):
        for name in ("pose", "pose/heading", "goal", "trajectory"):
            assert extra_scout(k, name) in entities, (k, name)
    assert "live sink" not in " ".join(  # no sink was dropped on the way
        json.loads((tmp_path / "run" / "summary.json").read_text()).get("warnings", []))
