"""Bad run settings are refused by the CLI before any run folder exists: exit 2, one
`error:` line naming the setting and the fix."""

import sys

import pytest

from activescout.episode.config import EpisodeConfig
from activescout.errors import UserError


def _cli(monkeypatch, capsys, *args) -> tuple[int, list[str]]:
    from activescout.cli.main import main

    monkeypatch.setattr(sys, "argv", ["activescout", *args])
    with pytest.raises(SystemExit) as info:
        main()
    return info.value.code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seed", "-5"], "--seed must be a non-negative integer, got -5"),
        (["--config", "CHOICE"], "unknown --choice 'wobble'"),
    ],
)
def test_run_refuses_bad_settings_in_one_line_before_the_run_folder(
        monkeypatch, capsys, tmp_path, args, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "choice.toml").write_text('choice = "wobble"\n')
    args = [str(tmp_path / "choice.toml") if a == "CHOICE" else a for a in args]
    code, err = _cli(monkeypatch, capsys, "run", "--policy", "gt-mi", "--run-dir", "run", *args)
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]
    assert list(tmp_path.iterdir()) == [tmp_path / "choice.toml"]  # no run folder, no runs/


def test_sweep_refuses_an_unknown_choice_rule_before_the_sweep_folder(
        monkeypatch, capsys, tmp_path):
    code, err = _cli(monkeypatch, capsys, "sweep", "--maps", "philly_cc", "--policies", "gt-mi",
                     "--seeds", "1", "--set", "choice=wobble", "--out", str(tmp_path / "out"))
    assert code == 2
    assert len(err) == 1 and "unknown --choice 'wobble'" in err[0]
    assert "proportional, softmax, argmax" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("choice", ["", "proportional", "softmax", "argmax"])
def test_every_choice_rule_and_the_policy_default_are_accepted(choice):
    assert EpisodeConfig(choice=choice).choice == choice


def test_seed_zero_is_a_seed():
    assert EpisodeConfig(seed=0).seed == 0
    with pytest.raises(UserError, match="--seed"):
        EpisodeConfig(seed=-1)
