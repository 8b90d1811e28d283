"""Every command's --help shows the defaults its option texts name: a ``[default: X]``
note is text, never read as a rich markup tag (and dropped). run's notes are its config
fields' values in `EpisodeConfig`, read from there (cli.run.noted)."""

import importlib.util
import re
from dataclasses import dataclass, fields

import pytest
import typer
from typer.main import get_command
from typer.testing import CliRunner

import activescout.episode.config as config_module
from activescout.camera import Intrinsics
from activescout.cli import run as run_module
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


#: run's options whose notes name no config field: the run folder, the viewer, and
#: typer's own notes of its False flags ("[default: no-force]").
NOT_CONFIG = {"--run-dir", "--live-address", "--force", "--live"}
#: What the words of a note stand for: the field's value (--nerf-steps 0: the profile's).
WORDS = {"the profile's": 0}
#: An option's row starts at the box's edge (after a required option's "*"); the lines
#: it wraps onto are indented to the help column.
ROW = re.compile(r"│ [* ]{0,3}(--[\w-]+)")
SHOWN_NOTE = re.compile(r"\[default: ([^\]]*)\]")


def option_rows(command_app: typer.Typer, *args: str) -> dict[str, str]:
    """Each option's row of ``ARGS --help`` on a wide terminal: its first option, and the
    row's text with the lines it wraps onto joined."""
    done = CliRunner().invoke(command_app, [*args, "--help"], env={"COLUMNS": "200"})
    assert done.exit_code == 0, done.output
    rows, option = {}, None
    for line in done.output.splitlines():
        if not line.startswith("│"):  # the box's top or bottom edge
            option = None
            continue
        start = ROW.match(line)
        option = start.group(1) if start else option
        if option:
            rows[option] = f"{rows.get(option, '')} {line.strip('│ ')}"
    return {option: " ".join(text.split()) for option, text in rows.items()}


def config_fields(command) -> dict[str, str]:
    """The config field each option of COMMAND sets, by its first option: the parameter's
    name, else the option's (``--map``)."""
    names = {field.name for field in fields(EpisodeConfig)}
    found = {}
    for param in command.params:
        option = param.opts[0]
        name = param.name if param.name in names else option.lstrip("-").replace("-", "_")
        if name in names:
            found[option] = name
    return found


def read_note(note: str, default: object) -> object:
    """The value a note writes, as the type of the field's default (None: not one)."""
    if note in WORDS:
        return WORDS[note]
    if isinstance(default, bool):
        return {"yes": True, "no": False}.get(note)
    if isinstance(default, str):
        return note
    try:  # "0, none": the value, then what it means
        return type(default)(note.split(",")[0])
    except ValueError:
        return None


def disagreeing_notes(rows: dict[str, str], command, defaults: EpisodeConfig) -> dict:
    """The notes of ``rows`` that are not their config field's value in ``defaults``,
    option -> (note, default); an option with a note and no field is one of them."""
    by_option = config_fields(command)
    wrong = {}
    for option, row in rows.items():
        notes = SHOWN_NOTE.findall(row)
        if not notes or option in NOT_CONFIG:
            continue
        if option not in by_option:
            wrong[option] = (notes, "no config field")
            continue
        default = getattr(defaults, by_option[option])
        if len(notes) != 1 or read_note(notes[0], default) != default:
            wrong[option] = (notes, default)
    return wrong


def test_every_note_of_run_is_its_config_fields_default():
    """Each ``[default: X]`` note on a row of run --help is the value the episode takes
    when the flag is left out, and every note the options write is on its row."""
    command = get_command(app).commands["run"]
    rows = option_rows(app, "run")
    assert not disagreeing_notes(rows, command, EpisodeConfig())
    written = {param.opts[0] for param in command.params if NOTE.search(param.help or "")}
    shown = {option for option, row in rows.items() if SHOWN_NOTE.search(row)}
    assert written - NOT_CONFIG <= set(config_fields(command))
    assert shown == written | {"--force", "--live"}, "typer adds the False flags' notes"
    assert len(written - NOT_CONFIG) >= 20, "the rows are found"


def test_a_default_changed_in_the_config_is_the_one_run_help_shows(monkeypatch):
    """The notes read EpisodeConfig, not a copy of its values: run.py loaded against a
    config with other defaults shows those."""
    @dataclass(frozen=True)
    class Changed(EpisodeConfig):
        targets: int = 7
        detect_prob: float = 0.5
        map: str = "nyc_stuy"
        nerf_steps: int = 4000

    monkeypatch.setattr(config_module, "EpisodeConfig", Changed)
    spec = importlib.util.spec_from_file_location("changed_run", run_module.__file__)
    changed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(changed)
    changed_app = typer.Typer(rich_markup_mode="rich")
    changed.register(changed_app)  # its one command: the app's --help is run's
    rows = option_rows(changed_app)
    command = get_command(changed_app)
    assert not disagreeing_notes(rows, command, Changed())
    assert rows["--targets"].endswith("[default: 7]")
    assert rows["--nerf-steps"].endswith("[default: 4000]")
    assert set(disagreeing_notes(rows, command, EpisodeConfig())) == {
        "--targets", "--detect-prob", "--map", "--nerf-steps"}


@pytest.mark.parametrize("command", COMMANDS)
def test_every_default_note_is_shown(command):
    notes = written_notes(command)
    shown = help_text(command)
    assert notes, "a default this command's help names is written as [default: X]"
    missing = [note for note in notes if note not in shown]
    assert not missing, missing


def test_render_help_shows_the_cameras_defaults():
    """render's --width, --height, --fov left out are `Intrinsics`' defaults, as shown."""
    rows = option_rows(app, "render")
    camera = Intrinsics()
    for option, value in [("--width", camera.width_px), ("--height", camera.height_px),
                          ("--fov", camera.hfov_deg)]:
        assert rows[option].endswith(f"[default: {value}]"), rows[option]


@pytest.mark.parametrize("command", COMMANDS)
def test_notes_read_plain_without_rich(command):
    """With ``TYPER_USE_RICH=0`` typer prints help texts as written: the notes carry no
    rich escape (cli/notes.py), and still show."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "TYPER_USE_RICH": "0", "COLUMNS": "200"}
    done = subprocess.run(
        [sys.executable, "-c", "from activescout.cli.main import main; main()", command,
         "--help"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    text = "".join(done.stdout.split())  # click wraps long words at hyphens, too
    assert "\\[" not in text
    for note in written_notes(command):
        assert "".join(note.split()) in text


def test_config_errors_name_the_flags_run_has_and_only_those():
    """An error names a field by its flag where ``run`` takes one (RUN_FLAGS), else by
    the key a config file and --set use: never a flag ``run`` does not have."""
    params = get_command(app).commands["run"].params
    run_flags = {opt for param in params for opt in param.opts}
    assert set(config_module.RUN_FLAGS.values()) <= run_flags
    field_names = {f.name for f in fields(EpisodeConfig)}
    assert set(config_module.RUN_FLAGS) <= field_names
    # every run flag that sets a config field is listed
    unlisted = {"--" + f.replace("_", "-") for f in field_names} & run_flags
    assert unlisted <= set(config_module.RUN_FLAGS.values())
