import pytest

from activescout.episode.config import EpisodeConfig, load_config_file
from activescout.errors import UserError


def test_defaults_follow_the_paper():
    c = EpisodeConfig()
    assert (c.survey_images, c.planning_steps, c.control_steps) == (30, 40, 30)
    assert c.total_steps == 1230
    assert (c.candidates, c.particles, c.lambda_, c.detect_prob) == (10, 10, 10.0, 0.95)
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
        ({"kernel": "square"}, "unknown motion kernel"),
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
