"""Every command's --help shows the defaults its option texts name: a ``[default: X]``
note is text, never read as a rich markup tag (and dropped)."""

import re

import pytest
from typer.main import get_command
from typer.testing import CliRunner

from activescout.cli.main import app
from activescout.episode.config import EpisodeConfig

COMMANDS = ["run", "report", "sweep", "fetch-map", "nerf-fit"]
#: A note as an option's help text writes it (with or without rich's escape).
NOTE = re.compile(r"\\?\[default: [^\]]*\]")


def help_text(*command: str) -> str:
    """``activescout COMMAND --help`` on a wide terminal, with the box and the line
    breaks of a wrapped help taken out (a note may wrap after ``default:``)."""
    done = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "200"})
    assert done.exit_code == 0, done.output
    return " ".join(done.output.replace("│", " ").split())


def written_notes(command: str) -> list[str]:
    """The default notes the options' help texts of COMMAND write, as they should read."""
    params = get_command(app).commands[command].params
    notes = [note for param in params for note in NOTE.findall(getattr(param, "help", "") or "")]
    return [note.removeprefix("\\") for note in notes]


def test_run_help_shows_the_configs_defaults():
    """Each on its option's row, the value the episode takes when the flag is left out."""
    shown = help_text("run")
    config = EpisodeConfig()
    for option, value in [("--targets", config.targets), ("--policy", config.policy),
                          ("--seed", config.seed), ("--map", config.map)]:
        # the option's own row: nothing bracketed between its name and the note
        note = rf"\[default: {re.escape(str(value))}\]"
        assert re.search(rf"{option} <\w+> [^[]*{note}", shown), option


@pytest.mark.parametrize("command", COMMANDS)
def test_every_default_note_is_shown(command):
    notes = written_notes(command)
    shown = help_text(command)
    assert notes, "a default this command's help names is written as [default: X]"
    missing = [note for note in notes if note not in shown]
    assert not missing, missing
