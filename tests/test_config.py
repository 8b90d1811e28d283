import pytest

from activescout.episode.config import RUN_FLAGS, EpisodeConfig, load_config_file
from activescout.errors import UserError
from activescout.maps.store import bundled_scenes


def test_defaults_follow_the_paper():
    c = EpisodeConfig()
    assert (c.survey_images, c.planning_steps, c.control_steps) == (30, 40, 30)
    assert c.total_steps == 1230
    assert (c.candidates, c.particles, c.detect_prob) == (10, 10, 0.95)
    assert c.lambda_ == 1000.0  # the paper's is 10 (docs/results.md, the scene term)
    assert (c.width_px, c.height_px, c.hfov_deg) == (320, 320, 90.0)
    assert c.policy == "nerf-mi"  # the paper's headline policy


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"policy": "teleport"}, "unknown policy"),
        ({"target_policy": "dance"}, "unknown target policy"),
        ({"targets": 0}, "--targets must be positive"),
        ({"planning_steps": -1}, "--planning-steps must be positive"),
        ({"detect_prob": 1.5}, "--detect-prob"),
        ({"kernel": "square"}, "unknown --kernel .square.; choose one of ring"),
    ],
)
def test_bad_values_are_refused_with_the_option_named(changes, message):
    with pytest.raises(UserError, match=message):
        EpisodeConfig().override(**changes)


def test_config_file_values_and_flag_override(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('policy = "gt-map"\ntargets = 7\nlambda = 3\n')
    values = load_config_file(path)
    config = EpisodeConfig().override(**values).override(targets=2, seed=None)
    assert (config.policy, config.targets, config.lambda_, config.seed) == ("gt-map", 2, 3.0, 88)


@pytest.mark.parametrize(
    "text, message",
    [
        ("colour = 3\n", "unknown config key 'colour'"),
        ('targets = "four"\n', "'targets' must be int"),
        ("targets = [\n", "not valid TOML"),
    ],
)
def test_bad_config_files(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=message):
        load_config_file(path)


def test_missing_config_file(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_config_file(tmp_path / "nope.toml")


def test_the_default_game_is_the_reference_protocol_with_the_principled_filter():
    c = EpisodeConfig()
    assert (c.target_policy, c.detect_rule, c.detect_range_m, c.seen_range_m) == (
        "active", "sprite", 1000.0, 0.0)
    assert (c.motion_rule, c.estimator, c.predict_stationary) == ("mass-keeping", "mean", False)
    assert c.predict_every == 10  # the filters' spread matched to the targets' speed
    assert c.predicts and not c.override(target_policy="stationary").predicts
    assert c.override(target_policy="stationary", predict_stationary=True).predicts


def test_the_default_scout_scores_its_whole_flight_and_takes_the_best(tmp_path):
    from activescout.planning.objectives import OBJECTIVES

    c = EpisodeConfig(policy="gt-mi")
    assert (c.camera_sweep, c.leg_views, c.choice) == ("reference", 4, "")
    assert OBJECTIVES[c.objective].choice_rule == "argmax"
    # the paper's rule stays three fields away, as docs/results.md gives it
    path = tmp_path / "paper.toml"
    path.write_text('camera_sweep = "turn"\nleg_views = 0\nchoice = "proportional"\n')
    paper = c.override(**load_config_file(path))
    assert (paper.camera_sweep, paper.leg_views, paper.choice) == ("turn", 0, "proportional")


@pytest.mark.parametrize("rule, resets", [("before", [10, 20, 30]), ("reference", [1, 11, 21, 31])])
def test_seen_buffer_reset_timing(rule, resets):
    c = EpisodeConfig(seen_reset=rule)
    assert [k for k in range(40) if c.seen_reset_before(k)] == resets


@pytest.mark.parametrize(
    "field, value", [("motion_rule", "teleport"), ("estimator", "mode"),
                     ("detect_rule", "psychic"), ("seen_reset", "never"),
                     ("filter_sees", "everything"), ("nerf_ground", "flat")]
)
def test_unknown_names_list_the_valid_ones(field, value):
    name = RUN_FLAGS.get(field, field)  # a field run has no flag for, by its key
    with pytest.raises(UserError, match=f"unknown {name} '{value}'; choose one of"):
        EpisodeConfig().override(**{field: value})


def test_scored_views_delay():
    c = EpisodeConfig(leg_views=0)
    assert c.scored_views_delay == 0
    every_step = c.override(predict_every=1)
    assert every_step.override(score_predicted=True).scored_views_delay == 25  # mid final turn
    assert every_step.override(score_predicted=True, leg_views=4).scored_views_delay == 15
    assert c.override(score_predicted=True).scored_views_delay == 2  # motion steps: 25 / 10
    # the default scores the leg: its views' mean time is mid-leg, not mid final turn
    assert EpisodeConfig(score_predicted=True, predict_every=1).scored_views_delay == 15
    assert c.override(score_predicted=True, target_policy="stationary").scored_views_delay == 0


def test_cell_altitude_defaults_to_the_targets_and_is_never_negative():

    scene = bundled_scenes()["philly_cc"]  # targets at 5 m
    assert scene.cell_altitude(EpisodeConfig().cell_altitude_m) == scene.target_altitude_m
    assert scene.cell_altitude(EpisodeConfig(cell_altitude_m=1.0).cell_altitude_m) == 1.0
    with pytest.raises(UserError, match="cell_altitude_m must be >= 0"):
        EpisodeConfig(cell_altitude_m=-1.0)


def test_the_sprite_likelihood_needs_the_sprite_sensor():
    assert EpisodeConfig(filter_sees="sprite").filter_sees == "sprite"
    with pytest.raises(UserError, match="filter_sees=sprite needs detect_rule=sprite"):
        EpisodeConfig(filter_sees="sprite", detect_rule="point")
    assert EpisodeConfig(planner_sees="sprite", policy="gt-mi").planner_sees == "sprite"
    with pytest.raises(UserError, match="planner_sees=sprite needs detect_rule=sprite"):
        EpisodeConfig(planner_sees="sprite", policy="gt-mi", detect_rule="point")
    with pytest.raises(UserError, match="planner_sees=sprite needs a gt-\\* policy"):
        EpisodeConfig(planner_sees="sprite", policy="nerf-mi")


def test_aimed_candidates_are_a_share_of_the_candidates():
    assert EpisodeConfig(candidates=10, aimed_candidates=10).aimed_candidates == 10
    with pytest.raises(UserError, match="aimed_candidates must be in \\[0, candidates = 10\\]"):
        EpisodeConfig(candidates=10, aimed_candidates=11)
    with pytest.raises(UserError, match="aimed_candidates"):
        EpisodeConfig(aimed_candidates=-1)
    with pytest.raises(UserError, match="aim_radius_m must be positive"):
        EpisodeConfig(aim_radius_m=0.0)


def test_the_lookahead_scores_each_later_leg_at_its_time():
    # the legs' views at control steps 15 + 30 d: the motion steps (every 10th) before
    assert EpisodeConfig(horizon=3, horizon_filters="predicted").ahead_delays == (4, 7)
    assert EpisodeConfig(horizon=3, horizon_filters="predicted", leg_views=0,
                         predict_every=1).ahead_delays == (55, 85)
    assert EpisodeConfig(horizon=3).ahead_delays == ()  # open loop
    assert EpisodeConfig(horizon=3, horizon_filters="predicted",
                         target_policy="stationary").ahead_delays == ()  # no motion step
