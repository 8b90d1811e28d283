"""Planning: objectives, candidates, the choice rule and trajectories."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from activescout.maps.synthetic import box_city
from activescout.planning import (
    binary_entropy,
    choice_probabilities,
    choose,
    detection_information,
    expected_detections,
    expected_error_reduction,
    expected_variance_reduction,
    free_path,
    plan_trajectory,
    sample_candidates,
    segments_free,
)
from activescout.planning.candidates import entropy_aims


@pytest.fixture(scope="module")
def wall_city():
    # A box taller than the altitude cap between x = -20 and 20: flights from west to
    # east must go around it in y.
    return box_city([(-20, -100, 20, 100, 200), (60, 60, 120, 120, 50)], altitude_cap_m=120)


# --- objectives -------------------------------------------------------------------------------


def brute_force_mi(w, v, p_d, p_f):
    """I(theta; y) by enumerating target cell x detection outcome."""
    q = p_d * v + p_f * (1 - v)
    p_y1 = float(np.sum(w * q))
    total = 0.0
    for c, y in itertools.product(range(len(w)), (0, 1)):
        p_y_given_c = q[c] if y else 1 - q[c]
        p_y = p_y1 if y else 1 - p_y1
        if w[c] > 0 and p_y_given_c > 0:
            total += w[c] * p_y_given_c * np.log(p_y_given_c / p_y)
    return total


def test_mi_matches_brute_force():
    rng = np.random.default_rng(0)
    weights = rng.random((3, 12)) ** 3
    weights[:, 5] = 0  # a building cell
    weights /= weights.sum(1, keepdims=True)
    vis = rng.random((4, 12))
    vis[0] = vis[0] > 0.5  # hard visibility too
    got = detection_information(weights, vis, 0.95, 1e-3)
    assert got.shape == (4, 3)
    want = [[brute_force_mi(w, v, 0.95, 1e-3) for w in weights] for v in vis]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-14)


def test_mi_zero_when_nothing_visible_and_max_at_half_mass():
    n = 10
    w = np.full((1, n), 1.0 / n)
    assert detection_information(w, np.zeros((1, n)), 0.95)[0, 0] == pytest.approx(0, abs=1e-15)
    # p_f = 0, p_d = 1: I = h(visible mass), largest (ln 2) at half the mass.
    vis = np.array([np.arange(n) < k for k in range(n + 1)], float)
    mi = detection_information(w, vis, 1.0, 0.0)[:, 0]
    assert mi.argmax() == n // 2
    assert mi[n // 2] == pytest.approx(np.log(2))
    np.testing.assert_allclose(mi, binary_entropy(np.arange(n + 1) / n), atol=1e-12)
    # Everything visible with a perfect detector: the outcome is certain, no information.
    assert mi[-1] == pytest.approx(0, abs=1e-12)


def test_expected_detections():
    w = np.array([[0.5, 0.5, 0.0], [0.0, 0.2, 0.8]])
    vis = np.array([[1.0, 0.0, 1.0], [0.5, 0.5, 0.5]])
    want = 0.9 * np.array([[0.5, 0.8], [0.5, 0.5]])
    np.testing.assert_allclose(expected_detections(w, vis, 0.9), want)
    with pytest.raises(ValueError, match="share N"):
        expected_detections(w, np.ones((2, 4)), 0.9)


def brute_force_reduction(spread, w, v, p_d, p_f):
    """``spread`` (of normalised weights) of the prior minus its expectation over the two
    outcomes of a view with visibility v."""
    q = p_d * v + p_f * (1 - v)
    p_y1 = float(np.sum(w * q))
    return (spread(w / w.sum()) - p_y1 * spread(w * q / (w * q).sum())
            - (1 - p_y1) * spread(w * (1 - q) / (w * (1 - q)).sum()))


def brute_force_variance_reduction(w, v, xy, p_d, p_f):
    """Prior trace of the covariance minus its expectation over the two outcomes."""
    def trace(u):
        return float((u * ((xy - u @ xy) ** 2).sum(1)).sum())

    return brute_force_reduction(trace, w, v, p_d, p_f)


def test_variance_reduction_matches_brute_force():
    rng = np.random.default_rng(1)
    weights = rng.random((3, 12)) ** 3
    weights /= weights.sum(1, keepdims=True)
    vis = rng.random((4, 12))
    vis[0] = vis[0] > 0.5
    xy = rng.normal(size=(12, 2)) * 100.0
    got = expected_variance_reduction(weights, vis, 0.95, 1e-3, xy)
    want = [[brute_force_variance_reduction(w, v, xy, 0.95, 1e-3) for w in weights] for v in vis]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    with pytest.raises(ValueError, match="cells_xy_m"):
        expected_variance_reduction(weights, vis, 0.95, 1e-3, xy[:5])


def test_variance_reduction_prefers_the_view_that_splits_distant_mass():
    # Half the mass at x = 0 m, half at x = 1000 m, a little near each.
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [1000.0, 0.0], [1010.0, 0.0]])
    w = np.array([[0.45, 0.05, 0.45, 0.05]])
    views = np.array([
        [1, 1, 0, 0],  # one mode: the outcome says which
        [1, 0, 1, 0],  # a cell of each mode: the outcome hardly moves the mean
        [1, 1, 1, 1],  # everything: the outcome is certain
        [0, 0, 0, 0],
    ], float)
    gain = expected_variance_reduction(w, views, 1.0, 0.0, xy)[:, 0]
    assert gain.argmax() == 0
    # Seeing one mode with a perfect detector leaves only the spread within a mode.
    prior = float(w[0] @ ((xy - w[0] @ xy) ** 2).sum(1))
    assert gain[0] == pytest.approx(prior - 0.5 * (2 * 0.9 * 0.1 * 10.0**2 / 1.0), rel=1e-9)
    assert gain[1] < 0.05 * gain[0]
    np.testing.assert_allclose(gain[2:], 0.0, atol=1e-9)


def brute_force_error_reduction(w, v, xy, p_d, p_f):
    """Prior mean distance to the posterior mean minus its expectation over the two
    outcomes, cell by cell."""
    def mean_distance(u):
        mean = sum(u[n] * xy[n] for n in range(len(u)))
        return sum(u[n] * np.hypot(*(xy[n] - mean)) for n in range(len(u)))

    return brute_force_reduction(mean_distance, w, v, p_d, p_f)


def test_error_reduction_matches_brute_force():
    rng = np.random.default_rng(2)
    weights = rng.random((3, 12)) ** 3
    weights /= weights.sum(1, keepdims=True)
    vis = rng.random((11, 12))  # more candidates than one block
    vis[0] = vis[0] > 0.5
    xy = rng.normal(size=(12, 2)) * 100.0
    got = expected_error_reduction(weights, vis, 0.95, 1e-3, xy)
    want = [[brute_force_error_reduction(w, v, xy, 0.95, 1e-3) for w in weights] for v in vis]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_error_reduction_counts_metres_not_squares():
    """Two filters, one split 1000 m apart, one 100 m apart: the view that settles the
    wide one gains 10x the metres (the variance would say 100x)."""
    xy = np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 500.0], [100.0, 500.0]])
    w = np.array([[0.5, 0.5, 0.0, 0.0], [0.0, 0.0, 0.5, 0.5]])
    views = np.eye(4)[[0, 2]]
    gain = expected_error_reduction(w, views, 1.0, 0.0, xy)
    np.testing.assert_allclose(gain, [[500.0, 0.0], [0.0, 50.0]], atol=1e-9)
    var = expected_variance_reduction(w, views, 1.0, 0.0, xy)
    assert var[0, 0] / var[1, 1] == pytest.approx(100.0)
    # a view of nothing or of everything changes no error
    np.testing.assert_allclose(expected_error_reduction(w, np.array([[0.0] * 4, [1.0] * 4]),
                                                        1.0, 0.0, xy), 0.0, atol=1e-9)


# --- choice -------------------------------------------------------------------------------------


def test_choose_rules():
    rng = np.random.default_rng(0)
    scores = np.array([0.0, 1.0, 3.0])
    np.testing.assert_allclose(choice_probabilities(scores), [0, 0.25, 0.75])
    np.testing.assert_allclose(choice_probabilities(scores, "argmax"), [0, 0, 1])
    soft = choice_probabilities(scores, "softmax", temperature=1.0)
    np.testing.assert_allclose(soft, np.exp(scores) / np.exp(scores).sum())
    np.testing.assert_allclose(choice_probabilities(np.zeros(4)), 0.25)
    np.testing.assert_allclose(choice_probabilities(np.zeros(4), "argmax"), 0.25)
    counts = np.bincount([choose(scores, rng) for _ in range(2000)], minlength=3)
    assert counts[0] == 0 and 0.7 < counts[2] / 2000 < 0.8
    assert choose(scores, rng, "argmax") == 2
    with pytest.raises(ValueError, match="unknown choice rule"):
        choose(scores, rng, "best")
    with pytest.raises(ValueError, match="NaN"):
        choose(np.array([np.nan, 1.0]), rng)


# --- candidates --------------------------------------------------------------------------------


def test_candidates_free_and_in_bounds(wall_city):
    rng = np.random.default_rng(3)
    bounds = ((-150.0, 150.0), (-150.0, 150.0))
    poses = sample_candidates(rng, wall_city, bounds, (30.0, 110.0), n_waypoints=10,
                              n_particles=10, particle_sigma_m=15.0)
    assert poses.shape == (10, 10, 5)
    xyz = poses[..., :3].reshape(-1, 3)
    assert wall_city.is_free(xyz).all()
    assert np.all((xyz[:, :2] >= -150) & (xyz[:, :2] <= 150))
    assert np.all((xyz[:, 2] >= 30) & (xyz[:, 2] <= 110))
    assert np.all((poses[..., 3] >= -180) & (poses[..., 3] < 180))
    assert np.all((poses[..., 4] >= -90) & (poses[..., 4] <= 0))
    # Particles cluster around their waypoint.
    spread = np.linalg.norm(poses[:, 1:, :3] - poses[:, :1, :3], axis=-1)
    assert np.median(spread) < 40
    again = sample_candidates(np.random.default_rng(3), wall_city, bounds, (30.0, 110.0),
                              particle_sigma_m=15.0)
    np.testing.assert_array_equal(poses, again)


def test_candidates_fail_clearly_in_solid_space(wall_city):
    with pytest.raises(ValueError, match="free waypoints"):
        sample_candidates(np.random.default_rng(0), wall_city, ((-15, 15), (-50, 50)),
                          (10, 100), max_tries=3)


def test_aimed_waypoints_lie_near_their_aims_and_none_draw_as_before(wall_city):
    bounds = ((-150.0, 150.0), (-150.0, 150.0))
    # Two aims beside the tall wall, one on open ground, one across the map.
    aims = np.array([[-30.0, 0.0], [100.0, -100.0], [-120.0, 120.0]])
    poses = sample_candidates(np.random.default_rng(5), wall_city, bounds, (30.0, 110.0),
                              n_waypoints=8, aims_xy_m=aims, aim_radius_m=25.0)
    waypoints = poses[:, 0, :3]
    assert wall_city.is_free(waypoints).all()
    gaps = np.linalg.norm(waypoints[5:, :2] - aims, axis=1)
    assert np.all(gaps <= 25.0), gaps
    # The uniform five are not held near the aims.
    assert np.linalg.norm(waypoints[:5, None, :2] - aims[None], axis=-1).min(axis=1).max() > 25
    plain = sample_candidates(np.random.default_rng(5), wall_city, bounds, (30.0, 110.0))
    none = sample_candidates(np.random.default_rng(5), wall_city, bounds, (30.0, 110.0),
                             aims_xy_m=np.zeros((0, 2)))
    np.testing.assert_array_equal(plain, none)
    with pytest.raises(ValueError, match="aims for"):
        sample_candidates(np.random.default_rng(5), wall_city, bounds, (30.0, 110.0),
                          n_waypoints=2, aims_xy_m=aims)


def test_an_aim_inside_a_building_falls_back_to_a_uniform_waypoint(wall_city):
    bounds = ((-150.0, 150.0), (-150.0, 150.0))
    # The wall (x in [-20, 20]) rises above the altitude cap: no free point within 5 m.
    poses = sample_candidates(np.random.default_rng(1), wall_city, bounds, (30.0, 110.0),
                              n_waypoints=4, aims_xy_m=np.array([[0.0, 0.0]]),
                              aim_radius_m=5.0, max_tries=5)
    assert poses.shape[0] == 4 and wall_city.is_free(poses[:, 0, :3]).all()


def test_entropy_aims_go_where_the_belief_is_spread():
    cells_xy = np.column_stack([np.arange(20.0), np.zeros(20)])
    found = np.zeros(20)
    found[0] = 1.0  # a found target's peaked filter: no entropy
    spare = np.zeros(20)
    spare[10:] = 0.1  # the spare, spread over ten cells no view has seen
    aims = entropy_aims(np.random.default_rng(0), np.stack([found, spare]), cells_xy, 200)
    assert aims.shape == (200, 2)
    assert set(aims[:, 0].astype(int)) == set(range(10, 20))
    assert len(entropy_aims(np.random.default_rng(0), found[None], cells_xy, 5)) == 0


# --- trajectories ------------------------------------------------------------------------------


def assert_never_inside(city, poses, path):
    assert city.is_free(poses[:, :3]).all()
    assert segments_free(city, path[:-1], path[1:]).all()


def test_straight_line_when_free(wall_city):
    start, goal = np.array([-100, -150, 60, 0, -30.0]), np.array([100, -150, 80, 90, -60.0])
    traj = plan_trajectory(start, goal, wall_city, n_steps=30, turn_steps=10)
    assert traj.method == "minsnap" and traj.warnings == []
    assert len(traj.path_m) == 2
    assert traj.poses.shape == (30, 5)
    np.testing.assert_allclose(traj.poses[19, :3], goal[:3])
    # Pitch is linear in time over the travel steps.
    np.testing.assert_allclose(traj.poses[:20, 4], np.linspace(-30, -60, 21)[1:])
    # The travel stays on the segment.
    d = traj.poses[:20, :3] - start[:3]
    direction = (goal[:3] - start[:3]) / np.linalg.norm(goal[:3] - start[:3])
    np.testing.assert_allclose(np.linalg.norm(np.cross(d, direction), axis=1), 0, atol=1e-6)


def test_goes_around_a_tall_building(wall_city):
    start, goal = np.array([-100, 0, 60, 0, -30.0]), np.array([100, 0, 60, 180, -45.0])
    traj = plan_trajectory(start, goal, wall_city, n_steps=30, turn_steps=10)
    assert traj.poses.shape == (30, 5)
    assert len(traj.path_m) > 2
    assert_never_inside(wall_city, traj.poses, traj.path_m)
    assert np.abs(traj.poses[:, 1]).max() > 100  # it went round the end of the wall
    np.testing.assert_allclose(traj.poses[19, :3], goal[:3], atol=1e-6)


def test_final_turn_covers_360_degrees(wall_city):
    start, goal = np.array([-100, -150, 60, 0, -30.0]), np.array([100, -150, 80, 90, -40.0])
    traj = plan_trajectory(start, goal, wall_city, n_steps=30, turn_steps=12,
                           rng=np.random.default_rng(0), pitch_wobble_deg=5.0)
    turn = traj.poses[17:]  # the arrival pose then 12 turn poses
    np.testing.assert_allclose(turn[:, :3], np.broadcast_to(goal[:3], turn[:, :3].shape))
    headings = np.sort(turn[:, 3] % 360)
    gaps = np.diff(np.r_[headings, headings[0] + 360])
    assert gaps.max() <= 30 + 1e-9
    assert np.ptp(turn[1:, 4]) > 2 and np.all(np.abs(turn[:, 4] + 40) <= 5 + 1e-9)
    assert turn[-1, 3] % 360 == pytest.approx(90)


@pytest.mark.parametrize("seed", range(6))
def test_random_start_goal_pairs_never_enter_buildings(wall_city, seed):
    rng = np.random.default_rng(seed)
    poses = sample_candidates(rng, wall_city, ((-180, 180), (-180, 180)), (20, 110),
                              n_waypoints=2, n_particles=1)
    traj = plan_trajectory(poses[0, 0], poses[1, 0], wall_city, n_steps=20, turn_steps=4, rng=rng)
    assert traj.poses.shape == (20, 5)
    assert_never_inside(wall_city, traj.poses, traj.path_m)
    np.testing.assert_allclose(traj.poses[15, :3], poses[1, 0, :3], atol=1e-6)


def test_fallback_when_minsnap_fails(wall_city, monkeypatch):
    import activescout.planning.trajectory as trajectory

    def broken(*args, **kwargs):
        raise ArithmeticError("singular KKT matrix")

    monkeypatch.setattr(trajectory, "_solve_minsnap", broken)
    start, goal = np.array([-100, 0, 60, 0, -30.0]), np.array([100, 0, 60, 180, -45.0])
    traj = plan_trajectory(start, goal, wall_city, n_steps=30, turn_steps=10)
    assert traj.method == "linear"
    assert any("QP failed" in w for w in traj.warnings)
    assert traj.poses.shape == (30, 5)
    assert_never_inside(wall_city, traj.poses, traj.path_m)
    np.testing.assert_allclose(traj.poses[19, :3], goal[:3])


def test_fallback_when_the_polynomial_collides(wall_city, monkeypatch):
    import activescout.planning.trajectory as trajectory

    real = trajectory._evaluate

    def bulging(traj, t):  # pretend the polynomial swings into the wall
        xyz, yaw = real(traj, t)
        if len(t) > 100:
            xyz = xyz.copy()
            xyz[len(t) // 2] = [0.0, 0.0, 50.0]
        return xyz, yaw

    monkeypatch.setattr(trajectory, "_evaluate", bulging)
    start, goal = np.array([-100, 0, 60, 0, -30.0]), np.array([100, 0, 60, 180, -45.0])
    traj = plan_trajectory(start, goal, wall_city, n_steps=30, turn_steps=10)
    assert traj.method == "linear"
    assert any("leaves free space" in w for w in traj.warnings)
    assert_never_inside(wall_city, traj.poses, traj.path_m)


def test_hover_and_bad_goal(wall_city):
    pose = np.array([-100, 0, 60, 10, -30.0])
    traj = plan_trajectory(pose, pose, wall_city, n_steps=10, turn_steps=4)
    assert traj.method == "hover" and traj.poses.shape == (10, 5)
    np.testing.assert_allclose(traj.poses[:, :3], np.tile(pose[:3], (10, 1)))
    inside = np.array([0, 0, 50, 0, -30.0])
    traj = plan_trajectory(pose, inside, wall_city, n_steps=10, turn_steps=4)
    assert any("not in free space" in w for w in traj.warnings)
    assert wall_city.is_free(traj.poses[:, :3]).all()
    with pytest.raises(ValueError, match="turn_steps"):
        plan_trajectory(pose, pose, wall_city, n_steps=5, turn_steps=5)


class CautiousFreeSpace:
    """The wall city as a NeRF belief sees it: space within ``band_m`` of a wall is not
    free (the belief's surfaces are dilated by a cell)."""

    def __init__(self, city, band_m: float) -> None:
        self.city, self.band_m = city, band_m

    def is_free(self, points_m):
        from activescout.planning.trajectory import free_with_clearance

        return free_with_clearance(self.city, points_m, self.band_m)


def test_a_start_the_belief_calls_occupied_is_left_not_hovered_at(wall_city):
    """A scout 3 m from a wall, inside the belief's 6 m band: it used to hover there for
    good ("no free path"); it now leaves straight to the nearest free point and flies on."""
    belief = CautiousFreeSpace(wall_city, band_m=6.0)
    start, goal = np.array([-23.0, 0, 60, 0, -30.0]), np.array([-100.0, 50, 60, 90, -45.0])
    assert wall_city.is_free(start[None, :3])[0] and not belief.is_free(start[None, :3])[0]
    traj = plan_trajectory(start, goal, belief, n_steps=30, turn_steps=10)
    assert traj.method != "hover"
    assert any("leaving straight to the free point" in w for w in traj.warnings)
    np.testing.assert_allclose(traj.poses[19, :3], goal[:3])
    assert wall_city.is_free(traj.poses[:, :3]).all()  # never into the real wall
    escape = traj.path_m[1]
    assert belief.is_free(escape[None])[0] and escape[0] < -26.0  # away from the wall
    assert np.linalg.norm(escape - start[:3]) <= 8.0


def test_free_path_is_free(wall_city):
    path = free_path(np.array([-100.0, 0, 60]), np.array([100.0, 10, 40]), wall_city)
    assert path is not None and len(path) >= 3
    assert segments_free(wall_city, path[:-1], path[1:]).all()


@pytest.fixture(scope="module")
def philly():
    from activescout.maps import load_city

    return load_city("philly_cc")


@pytest.mark.slow
def test_trajectories_never_enter_buildings_on_a_bundled_map(philly):
    scene = philly.scene
    rng = np.random.default_rng(88)
    poses = sample_candidates(rng, philly, (scene.grid_x_m, scene.grid_y_m),
                              scene.waypoint_altitude_m, n_waypoints=9, n_particles=1)[:, 0]
    around = 0
    for start, goal in zip(poses[:-1], poses[1:], strict=True):
        traj = plan_trajectory(start, goal, philly, n_steps=30, turn_steps=10, rng=rng)
        assert traj.poses.shape == (30, 5)
        assert_never_inside(philly, traj.poses, traj.path_m)
        np.testing.assert_allclose(traj.poses[19, :3], goal[:3], atol=1e-6)
        around += len(traj.path_m) > 2
    assert around >= 1  # some pairs need a detour


# --- objectives as objects: random and the reference code's scores --------------------------


class _CountingBelief:
    """A known map of the wall city that counts the views it is asked to render."""

    def __init__(self, city):
        from activescout.belief.base import SceneBelief

        self.city, self.rendered = city, 0
        self.scene_information = SceneBelief.scene_information.__get__(self)

    def is_free(self, points_m):
        return self.city.is_free(points_m, clearance_m=5.0)

    def visible_cells_turn(self, poses):
        self.rendered += len(poses)
        return (np.random.default_rng(len(poses)).random((len(poses), self.city.grid.n_cells))
                > 0.5).astype(float)


def _planner(objective, **changes):
    from activescout.planning.objectives import OBJECTIVES
    from activescout.planning.planner import ScoutPlanner

    o = OBJECTIVES[objective]
    settings = dict(objective=o, lambda_=10.0, choice_rule=o.choice_rule, detect_prob=0.95,
                    false_alarm_prob=1e-3, n_waypoints=6, n_particles=2)
    return ScoutPlanner(**{**settings, **changes})


def test_random_objective_renders_nothing_and_draws_uniformly(wall_city):
    belief = _CountingBelief(wall_city)
    planner = _planner("random")
    rng = np.random.default_rng(3)
    weights = np.full((2, wall_city.grid.n_cells), 1.0 / wall_city.grid.n_cells)
    chosen = [planner.plan(belief, weights, wall_city.scene, rng).chosen for _ in range(600)]
    assert belief.rendered == 0
    counts = np.bincount(chosen, minlength=6)
    assert counts.min() > 60 and counts.max() < 140  # 100 expected each, 4+ sigma bounds
    plan = _planner("mi").plan(belief, weights, wall_city.scene, rng)
    assert belief.rendered == 12 and plan.scores.std() > 0


def test_the_planner_aims_its_candidates_where_the_filters_are_spread(wall_city):
    belief, cells_xy = _CountingBelief(wall_city), wall_city.grid.centres_m
    # The spare is spread over the cells of one corner; the found target's filter peaks.
    corner = np.flatnonzero((cells_xy[:, 0] > 80) & (cells_xy[:, 1] < -80))
    weights = np.zeros((2, wall_city.grid.n_cells))
    weights[0, 0] = 1.0
    weights[1, corner] = 1.0 / len(corner)
    planner = _planner("mi", cells_xy_m=cells_xy, aimed_candidates=4, aim_radius_m=20.0)
    plan = planner.plan(belief, weights, wall_city.scene, np.random.default_rng(0))
    gaps = np.linalg.norm(plan.waypoints[:, None, :2] - cells_xy[corner][None], axis=-1)
    near = gaps.min(axis=1) <= 20.0
    assert near[2:].all() and not near[:2].all()  # the last four are aimed, two uniform


def test_reference_information_is_flat_and_its_softmax_uniform():
    """The reference code's MI, H(w) - H(p(z|theta)) / N: candidates differ by ~1e-4."""
    from activescout.planning.objectives import (
        reference_choice,
        reference_detection_images,
        reference_information,
    )

    rng = np.random.default_rng(0)
    n = 4000
    w = rng.random((3, n))
    w /= w.sum(axis=1, keepdims=True)
    vis = np.zeros((8, n))
    for c in range(8):
        vis[c, : 200 * (c + 1)] = 1.0  # candidates seeing 5 % .. 40 % of the cells
    terms = reference_information(w, vis, np.random.default_rng(1))
    images = reference_detection_images(vis, np.random.default_rng(1))
    np.testing.assert_allclose(images.sum(axis=1), 1.0)
    def entropy(p):
        return -((p + 1e-6) * np.log(p + 1e-6)).sum(-1)
    np.testing.assert_allclose(terms, entropy(w)[None] - entropy(images)[:, None] / n)
    assert np.ptp(terms, axis=0).max() < 1e-2
    picks = np.bincount([reference_choice(terms, rng) for _ in range(1600)], minlength=8)
    assert picks.min() > 140 and picks.max() < 260  # uniform: 200 each
    # the exact MI separates the same candidates by orders of magnitude more
    exact = detection_information(w, vis, 0.95)
    assert np.ptp(exact, axis=0).min() > 100 * np.ptp(terms, axis=0).max()


def test_reference_map_prefers_the_candidate_that_sees_more():
    from activescout.planning.objectives import reference_map

    n = 2000
    w = np.full((2, n), 1.0 / n)
    vis = np.zeros((3, n))
    vis[0, :100], vis[1, :500], vis[2, :1500] = 1.0, 1.0, 1.0
    score = reference_map(w, vis, np.random.default_rng(0)).sum(axis=1)
    assert np.argmax(score) == 2


def test_reference_camera_sweep():
    from activescout.planning.trajectory import reference_camera_sweep

    poses = np.zeros((30, 5))
    start, goal = np.array([0, 0, 50, 10.0, -20.0]), np.array([0, 0, 50, 100.0, -40.0])
    out = reference_camera_sweep(poses, start, goal, 10, np.random.default_rng(0))
    travel, turn = out[:20], out[20:]
    assert travel[0, 3] == pytest.approx(10.0) and travel[-1, 3] == pytest.approx(100.0)
    np.testing.assert_allclose(np.diff(np.unwrap(np.deg2rad(travel[:, 3]))).sum(),
                               np.deg2rad(450.0))  # 90 deg to the goal yaw plus a turn
    np.testing.assert_allclose(travel[[0, -1], 4], [-20.0, -40.0])
    assert turn[0, 3] == pytest.approx(10.0) and turn[-1, 3] == pytest.approx(100.0)
    assert np.all((turn[:, 4] >= -85) & (turn[:, 4] <= 0)) and turn[-1, 4] == -40.0


def test_leg_views_add_what_the_scout_sees_on_its_way(wall_city):
    from activescout.planning.planner import leg_visibility

    belief = _CountingBelief(wall_city)
    start = np.array([-150.0, 0.0, 100.0, 0.0, -30.0])
    waypoints = np.array([[150.0, 0.0, 100.0, 0.0, -30.0], [-140.0, 10.0, 100.0, 0.0, -30.0]])
    seen = leg_visibility(belief, start, waypoints, 5, wall_city.grid.n_cells)
    assert seen.shape == (2, wall_city.grid.n_cells) and np.all((seen >= 0) & (seen <= 1))
    # the first line crosses the 200 m tower at x = 0: that point is not rendered
    assert belief.rendered == 9
    weights = np.full((2, wall_city.grid.n_cells), 1.0 / wall_city.grid.n_cells)
    turn = _planner("map").plan(belief, weights, wall_city.scene, np.random.default_rng(0))
    leg = _planner("map", leg_views=3).plan(belief, weights, wall_city.scene,
                                            np.random.default_rng(0), start_pose=start)
    assert np.all(leg.detection_terms >= turn.detection_terms - 1e-12)
    assert np.any(leg.detection_terms > turn.detection_terms)


class _BlindBelief(_CountingBelief):
    """The wall city's free space, but no view sees any cell (a belief far from the truth)."""

    def visible_cells_turn(self, poses):
        self.rendered += len(poses)
        return np.zeros((len(poses), self.city.grid.n_cells))


def test_the_audit_scores_the_same_candidates_over_the_truth_and_leaves_the_choice(wall_city):
    start = np.array([-150.0, 0.0, 100.0, 0.0, -30.0])
    weights = np.full((2, wall_city.grid.n_cells), 1.0 / wall_city.grid.n_cells)
    planner = _planner("mi", leg_views=2)
    plain_rng, audited_rng = np.random.default_rng(4), np.random.default_rng(4)
    plain = planner.plan(_BlindBelief(wall_city), weights, wall_city.scene, plain_rng,
                         start_pose=start)
    truth = _CountingBelief(wall_city)
    audited = planner.plan_joint(_BlindBelief(wall_city), weights, wall_city.scene,
                                 audited_rng, 1, start_poses=start[None], audit=truth)[0]
    assert plain.true_detection_terms is None
    assert audited.chosen == plain.chosen
    np.testing.assert_array_equal(audited.scores, plain.scores)
    assert plain_rng.random() == audited_rng.random()  # the audit drew nothing
    assert np.all(audited.detection_terms < 1e-12)  # the blind belief sees nothing...
    assert audited.true_detection_terms.shape == audited.detection_terms.shape
    assert np.all(audited.true_detection_terms > 0)  # ...the truth sees half the cells
    # the audit renders the turns and the legs of the same candidates: 6 x (2 + 2)
    assert truth.rendered <= 6 * 2 + 6 * 2 and truth.rendered > 6 * 2


class _StrictTruth(_CountingBelief):
    """Refuses to render a pose inside a building, as the simulator does."""

    def visible_cells_turn(self, poses):
        assert self.is_free(poses[:, :3]).all(), "rendered a pose inside a building"
        return np.ones((len(poses), self.city.grid.n_cells))


def test_a_candidate_inside_a_true_building_sees_nothing_and_is_not_rendered(wall_city):
    from activescout.planning.planner import seen_from

    poses = np.array([[0.0, 0.0, 100.0, 0.0, -30.0],  # inside the 200 m wall
                      [-150.0, 0.0, 100.0, 0.0, -30.0]])
    seen = seen_from(_StrictTruth(wall_city), poses, wall_city.grid.n_cells)
    assert np.all(seen[0] == 0) and np.all(seen[1] == 1)


def test_at_the_default_weight_the_scene_terms_only_break_near_ties():
    from activescout.episode.config import EpisodeConfig

    # two candidates: the first sees more of the targets (0.30 against 0.25 nats), the
    # second more of the unknown scene (1.2 against 0.2 nats summed over its three terms)
    detection = np.array([[0.30], [0.25]])
    scene = {"rgb": np.array([0.1, 0.5]), "depth": np.array([0.1, 0.5]),
             "occ": np.array([0.0, 0.2])}
    default = _planner("mi", lambda_=EpisodeConfig().lambda_)
    assert default._scores(detection, scene).argmax() == 0
    assert _planner("mi", lambda_=10.0)._scores(detection, scene).argmax() == 1  # the paper's
    tie = np.array([[0.30], [0.30]])
    assert default._scores(tie, scene).argmax() == 1  # equal targets: the scene decides


# --- lookahead ---------------------------------------------------------------------------


def brute_force_joint_mi(w, views, p_d, p_f):
    """I(theta; y_1..y_m) of independent binary outcomes by enumerating all of them."""
    q = p_d * views + p_f * (1 - views)  # (m, N)
    total = 0.0
    for ys in itertools.product((0, 1), repeat=len(views)):
        y = np.array(ys)[:, None]
        p_y_given = np.prod(np.where(y == 1, q, 1 - q), axis=0)  # (N,)
        p_y = float(np.sum(w * p_y_given))
        keep = (w > 0) & (p_y_given > 0)
        total += np.sum(w[keep] * p_y_given[keep] * np.log(p_y_given[keep] / p_y))
    return total


def test_the_lookahead_prefers_the_view_that_leaves_a_good_next_one():
    # Six cells, one target uniform over them. On its own, c0 (cell 5) tells more than
    # c1 (cells 1-5, nearly all the mass: its outcome is nearly sure). The next leg's
    # only candidate sees cell 5 again: after c0 it repeats the view, after c1 it splits
    # c1's cells.
    w = np.full((1, 6), 1 / 6)
    views = np.array([[0, 0, 0, 0, 0, 1], [0, 1, 1, 1, 1, 1]], dtype=float)
    follow_up = np.array([0, 0, 0, 0, 0, 1], dtype=float)
    waypoints = np.zeros((2, 5))
    pools = (np.zeros((1, 1, 1, 5)), follow_up[None, None, None])
    planner = _planner("mi", leg_views=0, horizon=2, n_particles=1)
    ahead, _ = planner._ahead(None, w, np.random.default_rng(0), waypoints, views, [], pools)
    alone = detection_information(w, views, 0.95, 1e-3)[:, 0]
    both = [brute_force_joint_mi(w[0], np.stack([v, follow_up]), 0.95, 1e-3) for v in views]
    np.testing.assert_allclose(ahead, np.array(both) - alone, rtol=1e-9)
    assert np.argmax(alone) == 0 and np.argmax(alone + ahead) == 1
    # scored against the filters predicted to the later leg's time: a target that has
    # moved towards cell 0, which no view sees, makes the follow-up worth less
    moved = np.array([[0.5, 0.1, 0.1, 0.1, 0.1, 0.1]])
    predicted, _ = planner._ahead(None, w, np.random.default_rng(0), waypoints, views, [],
                                  pools, ahead_weights=[moved])
    expected = [brute_force_joint_mi(moved[0], np.stack([v, follow_up]), 0.95, 1e-3)
                - detection_information(moved, v[None], 0.95, 1e-3)[0, 0] for v in views]
    np.testing.assert_allclose(predicted, expected, rtol=1e-9)
    assert np.all(predicted < ahead)


def test_the_rollout_names_the_leg_it_would_fly_after_each_candidate():
    # Six cells, one target uniform over them. After c0 (cell 5) the pool's second view
    # (cell 0, unseen) adds more than its first (cell 5 again); after c1 (cells 0-1) the
    # first (cell 5) splits the four cells c1 did not see, the second only c1's two.
    w = np.full((1, 6), 1 / 6)
    views = np.array([[0, 0, 0, 0, 0, 1], [1, 1, 0, 0, 0, 0]], dtype=float)
    pool_views = np.array([[0, 0, 0, 0, 0, 1], [1, 0, 0, 0, 0, 0]], dtype=float)
    pool_poses = np.array([[[10.0, 0, 0, 0, 0]], [[20.0, 0, 0, 0, 0]]])  # (W', P, 5)
    pools = (pool_poses[None], pool_views[None, :, None])
    planner = _planner("mi", leg_views=0, horizon=2, n_particles=1)
    _, following = planner._ahead(None, w, np.random.default_rng(0), np.zeros((2, 5)),
                                  views, [], pools)
    joint = [[brute_force_joint_mi(w[0], np.stack([v, f]), 0.95, 1e-3) for f in pool_views]
             for v in views]
    assert [int(np.argmax(row)) for row in joint] == [1, 0]
    np.testing.assert_array_equal(following, pool_poses[[1, 0]])


class _NearBelief(_CountingBelief):
    """Sees the cells within 150 m of each pose: a view that depends on its pose alone."""

    def visible_cells_turn(self, poses):
        self.rendered += len(poses)
        offsets = self.city.grid.centres_m[None] - poses[:, None, :2]
        return (np.linalg.norm(offsets, axis=2) < 150.0).astype(float)


def test_a_carried_leg_joins_the_fresh_candidates_as_the_last(wall_city):
    belief = _NearBelief(wall_city)
    start = np.array([-150.0, 0.0, 100.0, 0.0, -30.0])
    weights = np.full((2, wall_city.grid.n_cells), 1.0 / wall_city.grid.n_cells)
    planner = _planner("mi", leg_views=2, horizon=2)
    plain = planner.plan(belief, weights, wall_city.scene, np.random.default_rng(5),
                         start_pose=start)
    assert plain.ahead_next.shape == plain.particles.shape
    np.testing.assert_array_equal(plain.next_leg, plain.ahead_next[plain.chosen])
    leg = plain.next_leg
    carried = planner.plan_joint(belief, weights, wall_city.scene, np.random.default_rng(5),
                                 1, start_poses=start[None], carried=leg[None])[0]
    # the same draws, pools and rollouts, and the carried leg scored beside them
    assert len(carried.waypoints) == len(plain.waypoints) + 1
    np.testing.assert_array_equal(carried.particles[:-1], plain.particles)
    np.testing.assert_array_equal(carried.particles[-1], leg)
    np.testing.assert_allclose(carried.detection_terms[:-1], plain.detection_terms)
    np.testing.assert_allclose(carried.ahead_terms[:-1], plain.ahead_terms)
    assert _planner("mi", leg_views=2).plan(belief, weights, wall_city.scene,
                                            np.random.default_rng(5)).next_leg is None


def test_a_longer_horizon_keeps_the_candidates_and_adds_the_rollout(wall_city):
    belief = _CountingBelief(wall_city)
    start = np.array([-150.0, 0.0, 100.0, 0.0, -30.0])
    weights = np.full((2, wall_city.grid.n_cells), 1.0 / wall_city.grid.n_cells)
    myopic = _planner("mi", leg_views=2).plan(belief, weights, wall_city.scene,
                                              np.random.default_rng(5), start_pose=start)
    rendered = belief.rendered
    ahead = _planner("mi", leg_views=2, horizon=3).plan(
        belief, weights, wall_city.scene, np.random.default_rng(5), start_pose=start)
    assert myopic.ahead_terms is None
    np.testing.assert_array_equal(ahead.waypoints, myopic.waypoints)
    np.testing.assert_array_equal(ahead.detection_terms, myopic.detection_terms)
    assert np.all(ahead.ahead_terms > 0)
    np.testing.assert_allclose(ahead.scores, myopic.scores + 10.0 * ahead.ahead_terms)
    # two pools of 6 x 2 turns, and each depth's legs from 6 chain ends to 6 waypoints
    # (points inside the wall are not rendered)
    assert rendered + 2 * 12 < belief.rendered - rendered <= rendered + 2 * 12 + 2 * 36 * 2


@pytest.mark.parametrize("weight", [0.0, 2.0])
def test_the_planner_takes_the_flight_cost_off_each_candidates_score(wall_city, weight):
    from activescout.planning.flight import FlightModel

    belief = _NearBelief(wall_city)
    grid = wall_city.grid
    rng = np.random.default_rng(4)
    weights = rng.dirichlet(np.full(grid.n_cells, 0.05), size=2)
    flight = FlightModel(np.zeros(grid.n_cells, dtype=bool),
                         lambda seen: _scatter_on(grid, seen), grid.centres_m, grid.cell_size_m)
    plain = _planner("mi").plan_joint(belief, weights, wall_city.scene,
                                      np.random.default_rng(5), 1)[0]
    costed = _planner("mi", flight_weight=weight).plan_joint(
        belief, weights, wall_city.scene, np.random.default_rng(5), 1, flight=flight)[0]
    np.testing.assert_array_equal(costed.waypoints, plain.waypoints)
    np.testing.assert_array_equal(costed.detection_terms, plain.detection_terms)
    if not weight:
        assert costed.flight_terms is None
        np.testing.assert_array_equal(costed.scores, plain.scores)
        return
    assert np.ptp(costed.flight_terms) > 0
    np.testing.assert_allclose(costed.scores, plain.scores - 10.0 * weight * costed.flight_terms)
    assert costed.chosen == int(np.argmax(costed.scores))


def _scatter_on(grid, seen):
    """A seen cell's mass goes to the unseen cell farthest from it (a wide move)."""
    unseen = np.flatnonzero(~seen)
    if not len(unseen):
        return sp.identity(grid.n_cells, format="csr")
    d = np.linalg.norm(grid.centres_m[:, None] - grid.centres_m[unseen][None], axis=-1)
    to = np.where(seen, unseen[np.argmax(d, axis=1)], np.arange(grid.n_cells))
    return sp.csr_matrix((np.ones(grid.n_cells), (np.arange(grid.n_cells), to)),
                         shape=(grid.n_cells, grid.n_cells))
