"""Presets, the scout policies' registry, and bad names on the command line."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from conftest import tiny_episode

from activescout.episode.config import (
    PRESETS_DIR,
    SCOUT_POLICIES,
    EpisodeConfig,
    available_presets,
    load_preset,
)
from activescout.errors import UserError
from activescout.planning.objectives import OBJECTIVES
from activescout.tracking import ESTIMATORS

#: What the reference preset changes, and only that (each a documented quirk).
REFERENCE_FIELDS = {
    "motion_rule": "unmasked",
    "estimator": "top500",
    "negative_update": "reference",
    "leg_views": 0,
    "survey": "reference",
    "candidates": 15,
    "particles": 1,
    "objective_score": "reference",
    "seen_reset": "reference",
    "predict_every": 1,
    "cell_altitude_m": 1.0,
}


def test_reference_preset_differs_from_the_default_exactly_in_its_documented_fields():
    assert "reference" in available_presets()
    default = EpisodeConfig().to_dict()
    preset = EpisodeConfig().override(**load_preset("reference")).to_dict()
    changed = {k: v for k, v in preset.items() if v != default[k]}
    assert changed == REFERENCE_FIELDS
    # every field in the file has a comment saying where in the reference code it is from
    lines = (PRESETS_DIR / "reference.toml").read_text().splitlines()
    for i, line in enumerate(lines):
        if "=" in line and not line.startswith("#"):
            above = next(a for a in reversed(lines[:i]) if not ("=" in a and a[0] != "#"))
            assert above.startswith("#"), line
    assert set(tomllib.loads("\n".join(lines))) == set(REFERENCE_FIELDS)


def test_reference_preset_objectives():
    config = EpisodeConfig(policy="gt-mi").override(**load_preset("reference"))
    assert config.objective == "reference-mi"
    assert OBJECTIVES[config.objective].choice_rule == "reference-softmax"
    assert config.override(policy="gt-map").objective == "reference-map"
    assert config.override(policy="gt-random").objective == "random"


def test_every_policy_names_a_registered_objective():
    assert {"gt-mi", "gt-map", "gt-random"} <= set(SCOUT_POLICIES)
    for policy in SCOUT_POLICIES:
        assert EpisodeConfig(policy=policy).objective in OBJECTIVES


def test_unknown_preset_lists_the_presets():
    with pytest.raises(UserError, match="unknown preset 'paper'; choose one of reference"):
        load_preset("paper")


# gt-mi under the preset is slow: the fast loop runs gt-mi episodes in test_episode.py
@pytest.mark.parametrize("policy", ["gt-random", pytest.param("gt-mi", marks=pytest.mark.slow)])
def test_episodes_run_under_the_reference_preset_and_with_a_random_scout(
    tmp_path, small_city, policy
):
    from activescout.episode.runner import run_episode

    config = tiny_episode(policy=policy, planning_steps=2).override(**load_preset("reference"))
    summary = run_episode(config, tmp_path / "run", city=small_city)
    assert summary["status"] == "complete"
    planning = pd.read_csv(tmp_path / "run" / "planning.csv")
    assert len(planning) == 2 * 15
    if policy == "gt-random":
        assert (planning["score"] == 0).all()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "activescout.cli.main", *args],
                          capture_output=True, text=True, cwd=Path(__file__).parents[1])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "paper"], "error: unknown preset 'paper'; choose one of reference"),
        (["--policy", "gt-best"], "error: unknown policy 'gt-best'; choose one of "
         + ", ".join(SCOUT_POLICIES)),
        (["--estimator", "mode"], "error: unknown --estimator 'mode'; choose one of "
         + ", ".join(ESTIMATORS)),
    ],
)
def test_bad_names_exit_2_with_one_error_line_and_no_run_folder(cli, tmp_path, args, message):
    code, err = cli("run", *args, "--run-dir", tmp_path / "run")
    assert code == 2
    assert err == [message]
    assert not (tmp_path / "run").exists()


@pytest.mark.slow  # a fresh interpreter imports the whole CLI (~3 s); the fast loop runs the
# same entry point in-process through the `cli` fixture (the tests above)
def test_the_installed_command_prints_the_one_line_and_exits_2(tmp_path):
    """The same contract across a real process boundary (no traceback, no progress bar)."""
    done = _cli("run", "--preset", "paper", "--run-dir", str(tmp_path / "run"))
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "error: unknown preset 'paper'; choose one of reference"]
    assert not (tmp_path / "run").exists()


def test_sweep_refuses_an_unknown_preset_before_writing(cli, tmp_path):
    code, err = cli("sweep", "--out", tmp_path / "sweep", "--maps", "philly_cc", "--policies",
                    "gt-mi", "--seeds", "1", "--preset", "paper")
    assert code == 2
    assert err == ["error: unknown preset 'paper'; choose one of reference"]
    assert not (tmp_path / "sweep").exists()
