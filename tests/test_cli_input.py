"""Bad run settings are refused by the CLI before any run folder exists: exit 2, one
`error:` line naming the setting and the fix."""

import pytest

from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seed", "-5"], "--seed must be a non-negative integer, got -5"),
        (["--config", "CHOICE"], "unknown choice 'wobble'"),
    ],
)
def test_run_refuses_bad_settings_in_one_line_before_the_run_folder(
        monkeypatch, cli, tmp_path, args, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "choice.toml").write_text('choice = "wobble"\n')
    args = [str(tmp_path / "choice.toml") if a == "CHOICE" else a for a in args]
    code, err = cli("run", "--policy", "gt-mi", "--run-dir", "run", *args)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert list(tmp_path.iterdir()) == [tmp_path / "choice.toml"]  # no run folder, no runs/


def test_sweep_refuses_an_unknown_choice_rule_before_the_sweep_folder(cli, tmp_path):
    code, err = cli("sweep", "--maps", "philly_cc", "--policies", "gt-mi",
                     "--seeds", "1", "--set", "choice=wobble", "--out", str(tmp_path / "out"))
    assert code == 2
    assert len(err) == 1 and "unknown choice 'wobble'" in err[0]
    assert "proportional, softmax, argmax" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("choice", ["", "proportional", "softmax", "argmax"])
def test_every_choice_rule_and_the_policy_default_are_accepted(choice):
    assert EpisodeConfig(choice=choice).choice == choice


def test_seed_zero_is_a_seed():
    assert EpisodeConfig(seed=0).seed == 0
    with pytest.raises(UserError, match="--seed"):
        EpisodeConfig(seed=-1)


#: One bad value of each kind of check, as a config file would hold it, and the error.
BAD_CONFIG_VALUES = [
    ('hfov_deg = 180.0', "hfov_deg must be in (0, 180) degrees, got 180.0"),
    ('hfov_deg = 0.0', "hfov_deg must be in (0, 180) degrees, got 0.0"),
    ('scoring_px = 0', "scoring_px must be positive, got 0"),
    ('nerf_render_px = -1', "nerf_render_px must be positive, got -1"),
    ('targets = 0', "--targets must be positive, got 0"),
    ('turn_steps = 30', "turn_steps must be in [0, control_steps), got 30"),
    ('detect_prob = 1.5', "--detect-prob must be in (0, 1], got 1.5"),
    ('false_alarm_prob = 0.99', "false_alarm_prob must be in [0, detect_prob)"),
    ('seen_range_m = -1.0', "seen_range_m >= 0"),
    ('choice_temperature = 0.0', "choice_temperature must be positive, got 0.0"),
    ('leg_views = -1', "leg_views must be >= 0, got -1"),
    ('horizon = 0', "horizon must be in [1, 4] planning steps, got 0"),
    ('horizon_filters = "future"', "unknown horizon_filters 'future'; choose one of"),
    ('carry_plan = true', "carry_plan carries the lookahead's next leg; use it with horizon >= 2"),
    ('flight_cost = -1.0', "flight_cost must be >= 0, got -1.0"),
    ('flight_cost = 1.0', "flight_cost predicts the targets' move by their rule; use it with "
                          "hiding_model = true"),
    ('visibility_px = -2', "visibility_px must be >= 0, got -2"),
    ('nerf_steps = -1', "--nerf-steps must be >= 0, got -1"),
    ('pretrain_steps = 2', "--pretrain-steps pretrains a NeRF; policy 'gt-mi' has none"),
    ('kernel = "square"', "unknown --kernel 'square'; choose one of"),
    ('survey = "spiral"', "unknown survey 'spiral'; choose one of"),
    ('device = "tpu"', "unknown device 'tpu'"),
    ('precision = "half"', "unknown precision 'half'"),
    ('map = "atlantis"', "unknown map 'atlantis'"),
]


@pytest.mark.parametrize("line, message", BAD_CONFIG_VALUES)
def test_run_refuses_each_bad_config_value_before_the_run_folder(
        monkeypatch, cli, tmp_path, line, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text(line + "\n")
    code, err = cli("run", "--policy", "gt-mi", "--run-dir", "run",
                     "--config", "bad.toml")
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert sorted(tmp_path.iterdir()) == [tmp_path / "bad.toml"]  # no run folder, no runs/


def test_run_refuses_an_unknown_nerf_profile_before_the_run_folder(
        monkeypatch, cli, tmp_path, small_city):
    from activescout.episode import runner

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runner, "load_city", lambda name: small_city)  # no map to build
    code, err = cli("run", "--policy", "nerf-mi", "--nerf-profile",
                     "huge", "--run-dir", "run")
    assert code == 2
    assert len(err) == 1 and "unknown NeRF profile 'huge'; choose one of" in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_a_policy_without_its_objective_is_refused(monkeypatch):
    from activescout.episode import config

    monkeypatch.setattr(config, "SCOUT_POLICIES", (*config.SCOUT_POLICIES, "gt-nothing"))
    with pytest.raises(UserError, match="policy 'gt-nothing' .* needs objective 'nothing'"):
        EpisodeConfig(policy="gt-nothing")
    for policy in config.SCOUT_POLICIES[:-1]:  # the shipped ones all have theirs
        for score in config.OBJECTIVE_SCORES:
            assert EpisodeConfig(policy=policy, objective_score=score).objective
