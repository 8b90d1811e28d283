"""`activescout sweep`: a grid of episodes, one run folder each, resumable, then a report."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from activescout.cli.notes import default_note
from activescout.cli.run import noted
from activescout.episode.config import available_presets, load_preset


def sweep(
    out: Path = typer.Option(..., "--out", help="Folder of the sweep: one run folder per run."),
    maps: str = typer.Option(None, help="Comma-separated map names, e.g. philly_cc,nyc_stuy."),
    policies: str = typer.Option(
        None, help="Comma-separated scout policies, e.g. gt-map,gt-mi,nerf-mi."
    ),
    seeds: str = typer.Option(None, help="Comma-separated seeds, e.g. 72,80,88."),
    target_policy: str = typer.Option(
        None, help=noted("Comma-separated target policies.", "target_policy")
    ),
    settings: list[str] = typer.Option(
        None, "--set", help="key=value of any run setting, for every run (repeatable)."
    ),
    preset: str = typer.Option(
        None, help=f"A shipped preset of run settings for every run: "
        f"{', '.join(available_presets())}. --file settings and --set override it."
    ),
    vary: list[str] = typer.Option(
        None, "--vary", help="key=v1,v2,... : one more axis of the grid over any run setting, "
        "e.g. --vary scouts=1,2,3 (repeatable; replaces that key of the file's vary table)."
    ),
    sweep_file: Path = typer.Option(
        None, "--file", help="TOML file: lists maps, policies, seeds, target_policies; "
        "a settings table; a vary table (field = list of values). Flags override it."
    ),
    executor: str = typer.Option("local", help="local (processes), ray, or inline."),
    workers: int = typer.Option(
        None, help="Local worker processes. " + default_note("one per core"), min=1
    ),
    ray_address: str = typer.Option(
        None, help="Ray cluster address: auto, HOST:6379 or ray://HOST:10001. "
        + default_note("start a local instance")
    ),
    report: bool = typer.Option(True, "--report/--no-report", help="Report on the sweep."),
) -> None:
    """Run every combination of the grid as its own run; rerun to resume."""
    from activescout.maps.store import available_maps  # trimesh: on use only
    from activescout.sweep import (
        MANIFEST,
        SweepSpec,
        load_sweep_file,
        make_executor,
        parse_list,
        parse_sets,
        prepare_maps,
        report_sweep,
    )
    from activescout.sweep.grid import parse_vary

    spec_args = load_sweep_file(sweep_file) if sweep_file else {}
    flags = {
        "maps": parse_list(maps, "maps"),
        "policies": parse_list(policies, "policies"),
        "seeds": parse_list(seeds, "seeds", int),
        "target_policies": parse_list(target_policy, "target-policy"),
    }
    spec_args.update({k: v for k, v in flags.items() if v is not None})
    spec_args["settings"] = {
        **(load_preset(preset) if preset else {}),
        **spec_args.get("settings", {}),
        **parse_sets(settings),
    }
    spec_args["vary"] = {**spec_args.get("vary", {}), **parse_vary(vary)}
    spec = SweepSpec(**{"maps": (), "policies": (), "seeds": (), **spec_args})
    runs = spec.runs(known_maps=available_maps())  # every check before anything is written
    console = Console(stderr=True)
    runner = make_executor(executor, workers=workers, ray_address=ray_address)
    try:
        prepare_maps(spec.maps, log=console.print)
        console.print(
            f"{len(runs)} runs on {runner.name} ({runner.slots} at once, "
            f"{getattr(runner, 'threads', '-')} threads each) into {out}"
        )
        result = _run_with_progress(spec, out, runner, runs, console)
    except KeyboardInterrupt:
        console.print(f"sweep interrupted; rerun the same command to resume ({out / MANIFEST})")
        raise
    finally:
        runner.close()
    counts = result.counts
    console.print(
        f"{counts.total} runs: {counts.done} done, {counts.skipped} already complete, "
        f"{counts.failed} failed, {counts.interrupted} interrupted in {result.wall_s:.0f} s"
    )
    for name in result.failed:
        console.print(f"  failed: {name}: {result.summaries[name].get('error', '?')}")
    if report:
        made = report_sweep(result)
        if made is None:
            console.print("(no report: `activescout report` is not available, or no run "
                          "recorded a step)")
        else:
            typer.echo(made.markdown)
            console.print(f"report: {made.out_dir}")
    typer.echo(str(out))
    if counts.failed or counts.interrupted:
        raise typer.Exit(1)


def _run_with_progress(spec, out, runner, runs, console):
    from activescout.sweep import run_sweep, stop_on_sigterm

    with Progress(
        TextColumn("[bold]sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("done {task.fields[done]}  running {task.fields[running]}  "
                   "failed {task.fields[failed]}"),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        task = bar.add_task("sweep", total=len(runs), done=0, running=0, failed=0)

        def update(counts) -> None:
            bar.update(task, completed=counts.finished, done=counts.done + counts.skipped,
                       running=counts.running, failed=counts.failed)

        with stop_on_sigterm():
            return run_sweep(spec, out, runner, runs=runs, on_update=update)


def register(app: typer.Typer) -> None:
    app.command("sweep")(sweep)
