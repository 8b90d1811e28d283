"""`activescout run`: one episode with a chosen scout policy and target policy."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from activescout.cli.notes import default_note
from activescout.episode.config import (
    SCOUT_POLICIES,
    EpisodeConfig,
    available_presets,
    load_config_file,
    load_preset,
)
from activescout.recording.run_folder import default_run_dir

#: What an unset flag falls back to: the one place the defaults are written, which the
#: options' ``[default: X]`` notes read.
DEFAULTS = EpisodeConfig()


def noted(text: str, field: str, means: dict | None = None) -> str:
    """``text`` and the ``[default: X]`` note of the config field an option sets: the
    field's value in `EpisodeConfig`, or what ``means`` says that value stands for
    (``{0: "the profile's"}``), written by :func:`cli.notes.default_note`."""
    value = getattr(DEFAULTS, field)
    return f"{text} {default_note((means or {}).get(value, shown(value)))}"


def shown(value: object) -> str:
    """A default as a note writes it: strings bare, yes/no, 30 for 30.0."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def run(
    map_name: str = typer.Option(
        None, "--map", help=noted("Map name (see `activescout maps`).", "map")
    ),
    policy: str = typer.Option(
        None, help=noted(f"Scout policy: {', '.join(SCOUT_POLICIES)}.", "policy")
    ),
    preset: str = typer.Option(
        None, help=f"A shipped preset of config fields: {', '.join(available_presets())} "
        "(the reference code's scout and filter in the same game). --config and flags "
        "override it."
    ),
    target_policy: str = typer.Option(
        None, help=noted("stationary, random-walk, goal, active (the paper's: a new hiding "
                         "goal each planning step, at most 20 edges) or evasive (re-hides "
                         "every step).", "target_policy")
    ),
    targets: int = typer.Option(None, help=noted("Number of targets.", "targets")),
    scouts: int = typer.Option(
        None, help=noted("Number of scouts (known-map policies): each flies its own survey "
                         "start and leg, one filter bank takes all their views.", "scouts")
    ),
    joint: str = typer.Option(
        None, help=noted("How several scouts plan: greedy (in turn, each by what its view "
                         "adds to the views chosen before it) or independent (each alone).",
                         "joint")
    ),
    scout_separation_m: float = typer.Option(
        None, help=noted("Least distance between two scouts (m): survey starts, waypoints, "
                         "and their legs at every control step (a scout with no such leg "
                         "holds).", "scout_separation_m")
    ),
    seed: int = typer.Option(None, help=noted("Seed of every random choice.", "seed")),
    planning_steps: int = typer.Option(
        None, help=noted("Planning steps after the survey.", "planning_steps")
    ),
    control_steps: int = typer.Option(
        None, help=noted("Control steps per planning step.", "control_steps")
    ),
    survey_images: int = typer.Option(
        None, help=noted("Images of the initial survey.", "survey_images")
    ),
    candidates: int = typer.Option(
        None, help=noted("Candidate waypoints per planning step.", "candidates")
    ),
    particles: int = typer.Option(
        None, help=noted("Pose particles per candidate.", "particles")
    ),
    lambda_: float = typer.Option(
        None, "--lambda", help=noted("Weight of the detection term against the scene "
                                     "terms (the paper's: 10).", "lambda_")
    ),
    detect_prob: float = typer.Option(
        None, help=noted("Detection probability of a visible target.", "detect_prob")
    ),
    kernel: str = typer.Option(
        None, help=noted("Filter motion kernel: ring (the reference code's) or gaussian.",
                         "kernel")
    ),
    motion_rule: str = typer.Option(
        None, help=noted("Filter motion step: mass-keeping (the kernel renormalised over the "
                         "free cells it reaches), masked or unmasked (the reference code's).",
                         "motion_rule")
    ),
    estimator: str = typer.Option(
        None, help=noted("Estimate shown in the progress bar and summary: mean (posterior "
                         "mean) or top500 (the reference code's) or median (spatial median); "
                         "metrics.csv records all three.", "estimator")
    ),
    detect_rule: str = typer.Option(
        None, help=noted("sprite (the reference's: a target is an 8 px point sprite, "
                         "detectable to --detect-range-m when any pixel of it is in sight), "
                         "point (its centre only) or pixels (at least 4 px of its box, "
                         "~640 m at 320 px).", "detect_rule")
    ),
    detect_range_m: float = typer.Option(
        None, help=noted("Farthest detection, and by default farthest seen cell (m).",
                         "detect_range_m")
    ),
    record_images: bool = typer.Option(
        None, "--images/--no-images",
        help=noted("Record RGB-D images in the MCAP.", "record_images")
    ),
    config_file: Path = typer.Option(
        None, "--config", help="TOML/JSON file of config values; flags override it."
    ),
    run_dir: Path = typer.Option(
        None, help="Run folder. " + default_note("runs/MAP-POLICY-TARGETS-sSEED-TIME")
    ),
    nerf_steps: int = typer.Option(
        None,
        help=noted("NeRF training steps after the survey and each planning step (4000: the "
                   "paper's NeRF:4k).", "nerf_steps", {0: "the profile's"}),
    ),
    pretrain_steps: int = typer.Option(
        None,
        help=noted("The paper's offline variant: first fly this many planning steps of "
                   "nerf-mi (own seed) and start the episode from that NeRF.",
                   "pretrain_steps", {0: "0, none"}),
    ),
    pretrain_nerf_steps: int = typer.Option(
        None,
        help=noted("Training steps per phase of the pretraining flight (the paper: 4000, "
                   "then --nerf-steps 2000).", "pretrain_nerf_steps", {0: "the profile's"}),
    ),
    nerf_profile: str = typer.Option(
        None, help=noted("NeRF profile: cpu-fast, cpu-fine, paper or tiny.", "nerf_profile")),
    device: str = typer.Option(
        None, help=noted("Where the NeRF trains: auto, cpu or cuda.", "device")),
    precision: str = typer.Option(
        None, help=noted("The NeRF MLP's dtype: auto (what the CPU or GPU runs fastest), fp32 "
                         "or bf16.", "precision")
    ),
    force: bool = typer.Option(False, help="Replace an existing run folder."),
    live: bool = typer.Option(False, help="Also stream the run to a Rerun viewer."),
    live_address: str = typer.Option(
        None,
        help="Rerun viewer to stream to, e.g. rerun+http://127.0.0.1:9876/proxy "
        + default_note("spawn one"),
    ),
) -> None:
    """Simulate one episode: survey, then planning steps of control steps, all recorded."""
    presets = load_preset(preset) if preset else {}
    values = load_config_file(config_file) if config_file else {}
    flags = dict(
        map=map_name,
        policy=policy,
        target_policy=target_policy,
        targets=targets,
        scouts=scouts,
        joint=joint,
        scout_separation_m=scout_separation_m,
        seed=seed,
        planning_steps=planning_steps,
        control_steps=control_steps,
        survey_images=survey_images,
        candidates=candidates,
        particles=particles,
        lambda_=lambda_,
        detect_prob=detect_prob,
        kernel=kernel,
        motion_rule=motion_rule,
        estimator=estimator,
        detect_rule=detect_rule,
        detect_range_m=detect_range_m,
        record_images=record_images,
        nerf_steps=nerf_steps,
        pretrain_steps=pretrain_steps,
        pretrain_nerf_steps=pretrain_nerf_steps,
        nerf_profile=nerf_profile,
        device=device,
        precision=precision,
    )
    config = DEFAULTS.override(**presets).override(**values).override(**flags)
    folder = run_dir or default_run_dir(
        Path("runs"), config.map, config.policy, config.target_policy, config.seed
    )
    from activescout.episode.runner import run_episode  # heavy (renderer, torch): load on use

    console = Console(stderr=True)
    bar = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        # this step's error, averaged over the targets: the run's TE mean (over time) is
        # printed at the end, and the two differ
        TextColumn("error now {task.fields[te]:>7.1f} m"),
        TimeElapsedColumn(),
        console=console,
    )
    task = bar.add_task(
        f"{config.map} {config.policy} vs {config.target_policy}",
        total=config.total_steps,
        te=float("nan"),
    )

    def progress(step: int, total: int, te: float) -> None:
        bar.start()  # on the first step only (a no-op after): bad input shows no bar
        bar.update(task, completed=step, total=total, te=te)

    try:
        summary = run_episode(
            config, folder, force=force, live=live, live_address=live_address, progress=progress
        )
    finally:
        bar.stop()
    console.print(
        f"TE mean {summary.get('te_mean_m', float('nan')):.1f} m, "
        f"min {summary.get('te_min_m', float('nan')):.1f} m, "
        f"max {summary.get('te_max_m', float('nan')):.1f} m "
        f"over {summary['steps']} steps in {summary['wall_s']:.0f} s"
    )
    typer.echo(str(folder))


def register(app: typer.Typer) -> None:
    app.command("run")(run)
