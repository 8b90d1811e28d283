"""`activescout nerf-fit`: train the NeRF ensemble on a simulated survey and show what it
knows (PSNR on held-out views, side-by-side PNGs: real | NeRF RGB | NeRF depth)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import typer

from activescout.cli.notes import default_note
from activescout.errors import UserError


def nerf_fit(
    map_name: str = typer.Option("philly_cc", "--map", help="Bundled or built map."),
    images: int = typer.Option(30, "--images", min=1, help="Survey images to train on."),
    steps: int = typer.Option(None, "--steps", min=0,
                              help="Training steps. "
                              + default_note("the profile's steps per phase")),
    profile: str = typer.Option("cpu-fast", "--profile", help="cpu-fast, cpu-fine, paper or tiny."),
    out: Path = typer.Option(Path("runs/nerf-fit"), "--out", help="Folder for PNGs + model."),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    precision: str = typer.Option(
        "auto", "--precision",
        help="The MLP's dtype: auto (what the CPU or GPU runs fastest), fp32, bf16."),
    held_out: int = typer.Option(4, "--held-out", min=1, help="Held-out views to score."),
    seed: int = typer.Option(0, "--seed"),
    threads: int = typer.Option(0, "--threads", min=0, help="Torch threads (0: all cores)."),
) -> None:
    """Capture a survey with the simulator, train the NeRF ensemble, score held-out views."""
    import torch
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from activescout.camera import Intrinsics
    from activescout.episode.survey import free_position_near, survey_poses
    from activescout.maps import load_city
    from activescout.nerf import NerfEnsemble, city_scene_box, get_profile, resolve_device
    from activescout.nerf.config import with_precision
    from activescout.nerf.precision import describe, machine_record
    from activescout.nerf.viz import side_by_side

    resolve_device(device)  # fail before the slow parts
    machine = machine_record(precision, device)
    cfg = with_precision(get_profile(profile), machine["precision"])
    torch.set_num_threads(threads or len(os.sched_getaffinity(0)))
    steps = cfg.steps_per_phase if steps is None else steps
    try:
        city = load_city(map_name)
    except KeyError as exc:
        raise UserError(str(exc.args[0])) from exc
    from activescout.sim import World

    intr = Intrinsics(cfg.image_px, cfg.image_px, cfg.hfov_deg)
    world = World(city, intr)
    rng = np.random.default_rng(seed)
    start = free_position_near(city, np.array([*city.scene.start_m[:2],
                                               city.scene.survey_altitude_m]))
    train_poses = survey_poses(start, city.scene, images, rng)
    # held-out views: the same turn at yaws between the training ones, pitch a little lower
    test_poses = survey_poses(start, city.scene, held_out, rng)
    test_poses[:, 3] += 180.0 / max(images, 1) + 7.0
    test_poses[:, 4] -= 5.0
    nerf = NerfEnsemble(city_scene_box(city), cfg, device=device, seed=seed, map_name=city.name)
    typer.echo(f"{city.name}: {images} survey images at {cfg.image_px} px, {steps} steps, "
               f"profile {cfg.name}, device {device}")
    typer.echo(describe(machine))
    for pose in train_poses:
        rgb, depth = world.render(pose)
        nerf.observe(rgb, depth, pose)
    chunk = 25
    with Progress(TextColumn("training"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("loss {task.fields[loss]:.4f}"), TimeElapsedColumn()) as bar:
        task = bar.add_task("train", total=steps, loss=float("nan"))
        done, seconds = 0, 0.0
        while done < steps:
            stats = nerf.train(min(chunk, steps - done))
            done += stats["steps"]
            seconds += stats["seconds"]
            bar.update(task, completed=done, loss=stats["loss"])
    out.mkdir(parents=True, exist_ok=True)
    scores = []
    for i, pose in enumerate(test_poses):
        rgb, depth = world.render(pose)
        pred = nerf.render(pose)
        psnr = nerf.psnr([(rgb, pose)])
        scores.append(psnr)
        side_by_side(rgb, depth, pred["rgb_mean"], pred["depth_mean"], out / f"view_{i:02d}.png")
        typer.echo(f"held-out view {i}: pose {np.round(pose, 1).tolist()}  PSNR {psnr:.2f} dB")
    model = nerf.save(out / "nerf.pt")
    typer.echo(f"trained {done} steps in {seconds:.1f} s; mean held-out PSNR "
               f"{np.mean(scores):.2f} dB; PNGs (real | NeRF RGB | NeRF depth) and {model.name} "
               f"in {out}")


def register(app: typer.Typer) -> None:
    app.command("nerf-fit")(nerf_fit)
