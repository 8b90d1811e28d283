"""NeRF ensemble benchmark: training throughput against a naive hash grid, and quality
(PSNR against wall time) on a philly_cc survey.

    python bench/bench_nerf.py                      # both parts, CPU, cpu-fast profile
    python bench/bench_nerf.py --part throughput --throughput-steps 20
    python bench/bench_nerf.py --part throughput --precision fp32   # rows but one in fp32
    python bench/bench_nerf.py --part quality --phase-seconds 30 --profile cpu-fast
    python bench/bench_nerf.py --part quality --profile cpu-fine --psnr-pixels 1024
    python bench/bench_nerf.py --part quality --psnr-pixels 1024 --free-space-weight 0
    python bench/bench_nerf.py --part quality --clock cpu --threads 1   # on a busy machine
    python bench/bench_nerf.py --device cuda --profile paper --phase-steps 4000
    python bench/bench_nerf.py --part occupancy --threads 1   # seen-space marking
    python bench/bench_nerf.py --part kernels --threads 1     # CPU kernels vs torch
    python bench/bench_nerf.py --part episode                 # a growing buffer vs the survey
    python bench/bench_nerf.py --part step    # a planning step's other parts, old vs new
    python bench/bench_nerf.py --part mlp     # the MLP alone: precision, width, compile

Throughput: the same survey images, sampler, renderer, loss and MLP (2 x 128) for each
encoding; the baseline is a pure-torch hash grid (a Python loop over 16 levels and 8
corners, fp32, the default Adam), the others use fused gathers (on CPU the planes' own
kernels, nerf/kernels.py), the MLP in the precision ``--precision`` resolves to (auto:
what the CPU at hand runs fastest, nerf/precision.py; the header says what it picked and
why) and lazy Adam on the touched table rows (the cpu profiles) or fused Adam over
every entry (for the ratio), at cpu-fast's 1024 rays per member and step. cpu-fast runs
in both precisions side by side, the one auto picks marked. The last row ("ceiling") is
cpu-fast with tables small enough to stay in cache: the cost of everything but the
encoding's tables, so its ratio bounds what any encoding can reach with this pipeline.
With 2 or more threads the bench runs the members' passes side by side
(nerf/trainer.py MemberThreads, the default; off with ACTIVESCOUT_MEMBER_THREADS=0);
"members in turn" is cpu-fast with them one after the other on all the threads.
Kernels: each fused CPU kernel of nerf/kernels.py against the torch expression it
replaces (which other devices run), on one cpu-fast member's batch of a survey step.
Episode: the episode's NeRF (built as an episode builds it) trained phase by phase while
its buffer grows to an episode's 1230 images, against the same config's throughput on
the survey in the same run (the ratio; see episode_part).
Step: a planning step's work besides training (marking the new images in the occupancy
grid, the PSNR, scene scoring, visibility, the snapshot) through the torch paths and
the PSNR on 1024 pixels against the default (the grid kernels, PSNR on 256), with a
check that both give the same results (see step_part).
MLP: the field's MLP alone, forward and backward on one member's training batch (the
rays' samples and the free-space points, as one step evaluates them), in one thread's
CPU time, for fp32 and bf16 at the profile's width and narrower, and compiled
(torch.compile of the MLP only), against the profile's MLP in fp32 (see mlp_part).
Quality: phase 1 trains on the 30-image survey (camera at 150 m, a full yaw turn, pitch
around -45 deg), phase 2 adds more views; after each phase (and at a few times inside
it) the PSNR of the ensemble-mean colour on the 20 most recent images,
the paper's Figure 7 metric.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np
import torch

from activescout.camera import Intrinsics
from activescout.episode.survey import free_position_near, survey_poses
from activescout.nerf import NerfEnsemble, city_scene_box, get_profile, precision
from activescout.nerf.config import with_precision
from activescout.nerf.field import Field


def survey(city, rng: np.random.Generator, n: int = 30) -> np.ndarray:
    """The episode's survey (activescout.episode.survey): a full yaw turn at the survey
    altitude above the start, pitch perturbed a few degrees around -45."""
    start = free_position_near(city, np.array([*city.scene.start_m[:2],
                                               city.scene.survey_altitude_m]))
    return survey_poses(start, city.scene, n, rng)


def extra_poses(city, rng: np.random.Generator, n: int = 10) -> np.ndarray:
    """A few more views: a yaw turn at a second waypoint, lower and off-centre."""
    x0, x1 = city.scene.grid_x_m
    y0, y1 = city.scene.grid_y_m
    x, y = x0 + 0.65 * (x1 - x0), y0 + 0.6 * (y1 - y0)
    yaw = np.arange(n) * 360.0 / n + 15.0
    pitch = -35.0 + rng.uniform(-5.0, 5.0, n)
    return np.stack([np.full(n, x), np.full(n, y), np.full(n, 120.0), yaw, pitch], axis=-1)


# what a phase's time budget counts (see --clock)
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def capture(world, poses: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    return [(*world.render(p), p) for p in poses]


def throughput(city, images, device: str, steps: int, rounds: int, seed: int,
               rays: int, free_space_weight: float | None = None,
               precision_setting: str = "auto") -> None:
    print(f"\n== training throughput ({len(images)} images, {rays} rays per member and step, "
          f"best of {rounds} rounds of "
          f"{steps} steps, rounds interleaved across variants; "
          f"device {device}, torch threads {torch.get_num_threads()}) ==")
    def with_rays(cfg):
        cfg = with_free_space_weight(cfg, free_space_weight)
        return dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer,
                                                                    rays_per_batch=rays))

    chosen = precision.choose(precision_setting, device)
    auto = precision.choose("auto", device)["precision"]
    print(f"precision {chosen['precision']} ({precision_setting}, chosen by "
          f"{chosen['chosen_by']}); auto picks {auto}; CPU {precision.cpu_info()['model']}, "
          f"flags {' '.join(precision.cpu_info()['flags'])}")
    if device == "cpu":
        print(f"MLP micro-benchmark (nerf/precision.py, {precision.BENCH_POINTS} points, one "
              f"thread's CPU time): fp32 {precision.mlp_step_ms(False):.1f} ms, bf16 "
              f"{precision.mlp_step_ms(True):.1f} ms per forward + backward")
    base, fine = (with_precision(with_rays(get_profile(name)), chosen["precision"])
                  for name in ("cpu-fast", "cpu-fine"))
    tc = base.trainer
    print(f"every variant: free-space loss weight {tc.free_space_weight}"
          + (f", {tc.free_space_points} points per member and step (in ms/step, not counted"
             f" as samples)" if tc.free_space_weight > 0 else ""))
    variants = {
        "naive hash (baseline)": dataclasses.replace(
            base, encoding=dataclasses.replace(base.encoding, kind="hash-naive"),
            field=dataclasses.replace(base.field, sort_cell_m=0.0),
            trainer=dataclasses.replace(base.trainer, bf16=False, fused_adam=False)),
        "fused hash, bf16, fused Adam": dataclasses.replace(
            base, encoding=dataclasses.replace(base.encoding, kind="hash"),
            trainer=dataclasses.replace(base.trainer, lazy_tables=False)),
        **{f"planes (cpu-fast), {p}" + (" (auto)" if p == auto else ""):
           with_precision(base, p) for p in ("fp32", "bf16")},
        "planes (cpu-fast), members in turn": base,
        "planes (cpu-fast), dense fused Adam": dataclasses.replace(
            base, trainer=dataclasses.replace(base.trainer, lazy_tables=False)),
        "planes 1 m, dense fused Adam": dataclasses.replace(
            fine, trainer=dataclasses.replace(fine.trainer, lazy_tables=False)),
        "planes 1 m, lazy Adam (cpu-fine)": fine,
        # not a model: cpu-fast with 32-128 m texels, whose ~2 k-row tables stay in cache
        # and cost almost nothing to update; what is left is the pipeline every variant
        # shares (sampler, 2 x 128 MLP, compositing, losses, refresh), so the ratio of
        # this row is the most any encoding can reach here
        "ceiling: tables in cache": dataclasses.replace(base, encoding=dataclasses.replace(
            base.encoding, plane_coarsest_m=128.0, plane_finest_m=64.0, side_plane_m=128.0,
            z_coarsest_m=64.0, z_finest_m=32.0)),
    }
    nerfs = {}
    for name, cfg in variants.items():
        nerf = NerfEnsemble(city_scene_box(city), cfg, device=device, seed=seed,
                            map_name=city.name)
        for rgb, depth, pose in images:
            nerf.observe(rgb, depth, pose)
        nerf.trainer.members.enabled = "in turn" not in name
        nerf.train(2)  # warm-up (allocations, first optimiser state)
        nerfs[name] = nerf
    best: dict[str, dict] = {}
    for _ in range(rounds):
        for name, nerf in nerfs.items():
            # the baseline too: every round then holds one occupancy refresh
            stats = nerf.train(steps)
            if name not in best or stats["samples_per_s"] > best[name]["samples_per_s"]:
                best[name] = stats
    for name, stats in best.items():
        params = sum(p.numel() for p in nerfs[name].fields.parameters())
        print(f"{name:30s} {stats['samples_per_s'] / 1e6:7.3f} M samples/s  "
              f"{stats['rays_per_s'] / 1e3:7.1f} k rays/s  "
              f"{stats['seconds'] / stats['steps'] * 1e3:8.1f} ms/step  "
              f"({params / 1e6:.1f} M params)")
    ref = best["naive hash (baseline)"]
    for name, stats in best.items():
        print(f"ratio {name:30s} {stats['samples_per_s'] / ref['samples_per_s']:6.1f}x "
              f"samples/s, {stats['rays_per_s'] / ref['rays_per_s']:6.1f}x rays/s")


def waypoint_turns(city, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` views as a flight's planning steps take them: yaw turns of 10 headings at
    random free waypoints over the filter grid, at the waypoint altitudes, pitch around
    -35 deg."""
    scene, poses = city.scene, []
    while len(poses) < n:
        x, y = rng.uniform(*scene.grid_x_m), rng.uniform(*scene.grid_y_m)
        at = free_position_near(city, np.array([x, y, rng.uniform(*scene.waypoint_altitude_m)]))
        yaw = np.arange(10) * 36.0 + rng.uniform(0.0, 36.0)
        pitch = -35.0 + rng.uniform(-5.0, 5.0, 10)
        poses += [np.array([*at, yaw[i], pitch[i]]) for i in range(10)]
    return np.stack(poses[:n])


def episode_part(city, world, args) -> None:
    """The episode's training steps against the throughput row, in one run.

    The NeRF is built as an episode builds it (``belief.factory.nerf_belief`` of an
    ``EpisodeConfig`` with this profile, precision and device: the same rays, samples,
    free-space loss, occupancy refresh). Its buffer grows from the 30-image survey to
    ``--episode-images`` in ``--episode-phases`` phases of ``--episode-steps`` training
    steps (default the profile's steps per phase; an episode runs 40 phases of 30
    images). ``--episode-views`` distinct views (waypoint yaw turns) are rendered and
    replayed in turn to fill the buffer: the buffer has its full size, the occupancy grid
    what those views saw. The throughput row is the same config on the survey only, best
    of ``--rounds`` rounds of ``--throughput-steps`` steps, one round before each phase
    so that both see the same load."""
    from activescout.belief.factory import nerf_belief
    from activescout.episode.config import EpisodeConfig

    config = EpisodeConfig(map=city.name, policy="nerf-mi", nerf_profile=args.profile,
                           precision=args.precision, device=args.device, seed=args.seed)
    survey_images = capture(world, survey(city, np.random.default_rng(args.seed)))
    t0 = time.perf_counter()
    views = capture(world, waypoint_turns(city, np.random.default_rng(args.seed + 1),
                                          args.episode_views))
    render_s = time.perf_counter() - t0
    reference = nerf_belief(config, city).nerf
    belief = nerf_belief(config, city)
    nerf, steps = belief.nerf, args.episode_steps or belief.steps_per_phase
    for target in (reference, nerf):
        for rgb, depth, pose in survey_images:
            target.observe(rgb, depth, pose)
        target.train(2)  # warm-up (allocations, first optimiser state)
    per_phase = max(1, -(-(args.episode_images - nerf.n_images) // args.episode_phases))
    print(f"\n== episode replay: {config.nerf_profile}, MLP "
          f"{'bf16' if nerf.cfg.trainer.bf16 else 'fp32'}, "
          f"{nerf.cfg.trainer.rays_per_batch} rays per member and step, free-space weight "
          f"{nerf.cfg.trainer.free_space_weight}, torch threads {torch.get_num_threads()}, "
          f"load average {os.getloadavg()[0]:.1f}; {len(views)} distinct views rendered in "
          f"{render_s:.1f} s, replayed to {args.episode_images} images, {per_phase} per "
          f"phase, {steps} steps per phase ==")
    rows = []  # per phase: (throughput wall ms, cpu ms; episode wall ms, cpu ms) per step
    for phase in range(args.episode_phases):
        wall, cpu = timed(reference.train, args.throughput_steps)
        added = 0
        while added < per_phase and nerf.n_images < args.episode_images:
            rgb, depth, pose = views[(nerf.n_images - len(survey_images)) % len(views)]
            if nerf.n_images - len(survey_images) < len(views):
                nerf.observe(rgb, depth, pose)
            else:  # a view seen before: its occupancy marks are already there
                counts = nerf.rng.poisson(1.0, size=nerf.members)
                nerf.buffer.append(rgb, depth.astype(np.float32), pose, counts)
                nerf.occupancy._forget_derived()  # the refresh new images cause
            added += 1
        ep_wall, ep_cpu = timed(nerf.train, steps)
        rows.append((wall / args.throughput_steps, cpu / args.throughput_steps,
                     ep_wall / steps, ep_cpu / steps))
        t, tc, e, ec = (x * 1e3 for x in rows[-1])
        line = (f"  phase {phase + 1}: {nerf.n_images:5d} images, {e:7.1f} ms/step ({ec:7.1f} "
                f"ms CPU); the throughput round before it {t:7.1f} ms/step ({tc:7.1f} ms CPU): "
                f"{e / t:.2f}x wall, {ec / tc:.2f}x CPU")
        if args.episode_psnr:
            t0 = time.perf_counter()
            sampled = nerf.psnr(20, pixels=belief_psnr_pixels())
            sampled_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            whole = nerf.psnr(20)
            line += (f"; PSNR of the 20 newest: {sampled:.2f} dB on {belief_psnr_pixels()} "
                     f"pixels each ({sampled_s:.1f} s), {whole:.2f} dB whole "
                     f"({time.perf_counter() - t0:.1f} s)")
        print(line)
    t, tc, e, ec = (np.array(col) * 1e3 for col in zip(*rows, strict=True))
    print(f"throughput row (survey): best round {t.min():.1f} ms/step, mean {t.mean():.1f} "
          f"({tc.mean():.1f} ms CPU)")
    print(f"episode replay (mean over {len(rows) * steps} steps): {e.mean():.1f} ms/step "
          f"({ec.mean():.1f} ms CPU)")
    print(f"ratio episode / throughput: {e.mean() / t.mean():.2f}x wall, "
          f"{ec.mean() / tc.mean():.2f}x CPU (against the best round: {e.mean() / t.min():.2f}x)")


def step_part(city, world, args) -> None:
    """One planning step's work besides training, through the torch paths (the baseline:
    ``grid_kernels.enabled = False``, the PSNR on 1024 pixels per image) and the default
    (the grid kernels, the PSNR on ``EpisodeConfig.psnr_pixels``), in the same run.

    The episode's NeRF belief (``belief.factory.nerf_belief`` of a default nerf-mi
    ``EpisodeConfig``: cpu-fast, the precision ``--precision`` resolves to) observes the
    30-image survey and trains ``--episode-steps`` steps (default the profile's); it is
    saved and loaded twice, so both paths start from the same state. Each path then
    marks the 30 images of three waypoint yaw turns in its occupancy grid (an episode's
    30 control steps; timed), trains ``--step-train`` steps (by default the profile's,
    as the episode's update does; not timed: both paths train alike) and times the PSNR
    of the 20 newest images, the scene information of 100 poses (10 candidates x 10
    particles, their yaw turns, ``scoring_px``), the visibility of those poses and the
    recorded snapshot. It checks that both paths give the same grid, scene terms,
    visibility and snapshot, and the same PSNR on the same pixels."""
    import tempfile

    from activescout.belief.factory import nerf_belief
    from activescout.belief.nerf import PSNR_PIXELS
    from activescout.episode.config import EpisodeConfig
    from activescout.nerf import grid_kernels

    config = EpisodeConfig(map=city.name, policy="nerf-mi", nerf_profile=args.profile,
                           precision=args.precision, device=args.device, seed=args.seed)
    survey_images = capture(world, survey(city, np.random.default_rng(args.seed)))
    views = capture(world, waypoint_turns(city, np.random.default_rng(args.seed + 1), 30))
    poses = waypoint_turns(city, np.random.default_rng(args.seed + 2), 100)
    first = nerf_belief(config, city)
    for rgb, depth, pose in survey_images:
        first.observe(rgb, depth, pose)
    steps = args.episode_steps or first.steps_per_phase
    first.nerf.train(steps)
    step_train = first.steps_per_phase if args.step_train is None else args.step_train
    info = precision.cpu_info()
    print(f"\n== one planning step besides training: {config.nerf_profile}, MLP "
          f"{'bf16' if first.nerf.cfg.trainer.bf16 else 'fp32'}, torch threads "
          f"{torch.get_num_threads()}; CPU {info['model']}, flags {' '.join(info['flags'])}; "
          f"load average {os.getloadavg()[0]:.1f}; trained {steps} steps on the survey, "
          f"{step_train} after marking the new images ==")
    with tempfile.TemporaryDirectory() as tmp:
        path = first.nerf.save(f"{tmp}/nerf.pt", images=True)
        paths = {"torch paths, PSNR 1024 px (baseline)": (False, 1024),
                 f"grid kernels, PSNR {PSNR_PIXELS} px (default)": (True, PSNR_PIXELS)}
        results = {name: _step_parts(config, city, path, views, poses, kernels_on, pixels,
                                     step_train)
                   for name, (kernels_on, pixels) in paths.items()}
        grid_kernels.enabled = True
    (base_name, base), (name, ours) = results.items()
    print(f"{'part':<22} {'baseline wall':>13} {'CPU':>8} {'default wall':>13} {'CPU':>8}"
          f" {'CPU ratio':>9}")
    for part in base["seconds"]:
        (bw, bc), (ow, oc) = base["seconds"][part], ours["seconds"][part]
        print(f"{part:<22} {bw:12.2f}s {bc:7.2f}s {ow:12.2f}s {oc:7.2f}s {bc / oc:8.1f}x")
    totals = [np.sum([v[i] for v in r["seconds"].values()]) for r in (base, ours) for i in (0, 1)]
    print(f"{'total':<22} {totals[0]:12.2f}s {totals[1]:7.2f}s {totals[2]:12.2f}s "
          f"{totals[3]:7.2f}s {totals[1] / totals[3]:8.1f}x  (wall {totals[0] / totals[2]:.1f}x)")
    same = {key: _same(base["out"][key], ours["out"][key]) for key in base["out"]}
    print(f"baseline: {base_name}; default: {name}")
    print("the same results: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in same.items()))
    print(f"PSNR of the 20 newest: {base['psnr_db']:.2f} dB on 1024 pixels each, "
          f"{ours['psnr_db']:.2f} dB on {PSNR_PIXELS}")


def _step_parts(config, city, path, views, poses, kernels_on: bool, psnr_pixels: int,
                train_steps: int) -> dict:
    """The timed parts of a planning step (wall, CPU seconds each) on the belief loaded
    from ``path``, with the grid kernels on or off, and what they gave."""
    from activescout.belief.factory import nerf_belief
    from activescout.nerf import grid_kernels

    grid_kernels.enabled = kernels_on
    belief = nerf_belief(config, city)
    belief.nerf = NerfEnsemble.load(path, city.name, device=config.device
                                    if config.device != "auto" else "cpu")
    seconds, out = {}, {}

    def part(name, fn):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        seconds[name] = (time.perf_counter() - wall, time.process_time() - cpu)
        return result

    part("mark 30 images", lambda: [belief.observe(rgb, depth, pose)
                                    for rgb, depth, pose in views])
    out["seen and surface"] = (belief.nerf.occupancy.seen, belief.nerf.occupancy.surface)
    if train_steps:
        belief.nerf.train(train_steps)
    psnr_db = part("PSNR", lambda: belief.nerf.psnr(20, pixels=psnr_pixels))
    out["PSNR on 256 px"] = belief.nerf.psnr(20, pixels=256)  # the same pixels either way
    out["scene terms"] = part("scene scoring", lambda: belief.scene_information(poses))
    out["visibility"] = part("visibility", lambda: belief.visible_cells_turn(poses))
    out["snapshot"] = part("snapshot", lambda: belief.snapshot(poses[0]))
    return {"seconds": seconds, "out": out, "psnr_db": psnr_db}


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def timed(train, steps: int) -> tuple[float, float]:
    """Wall and CPU seconds (this process, every thread) of ``train(steps)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    train(steps)
    return time.perf_counter() - wall, time.process_time() - cpu


def belief_psnr_pixels() -> int:
    from activescout.belief.nerf import PSNR_PIXELS

    return PSNR_PIXELS


def mlp_part(city, world, args) -> None:
    """The MLP's cost, variant by variant, and its share of the whole training step, on
    one thread (an episode trains each member on a thread of its own). Rows are
    interleaved round by round and timed in the thread's CPU time, so other jobs on the
    cores stretch none of them."""
    from torch import nn

    from activescout.belief.factory import nerf_belief
    from activescout.episode.config import EpisodeConfig

    cfg = get_profile(args.profile)
    tc, sc = cfg.trainer, cfg.sampler
    points = tc.rays_per_batch * (sc.surface_samples + sc.free_samples) + (
        tc.free_space_points if tc.free_space_weight > 0 else 0)
    generator = torch.Generator().manual_seed(args.seed)
    width, layers = cfg.field.hidden_width, cfg.field.hidden_layers

    def mlp(hidden: int) -> nn.Module:  # the field's own MLP, at another width
        field_cfg = dataclasses.replace(cfg.field, hidden_width=hidden)
        return Field(np.zeros(3), np.array([64.0, 64.0, 32.0]), cfg.encoding, field_cfg,
                     generator).mlp

    in_dim = mlp(width)[0].in_features
    features = torch.rand(points, in_dim, generator=generator, requires_grad=True)

    def step(module: nn.Module, bf16: bool):
        def run() -> None:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                raw = module(features)
            raw.float().square().mean().backward()
        return run

    variants = {f"{layers} x {w}, {p}": step(mlp(w), p == "bf16")
                for w in dict.fromkeys((width, width * 3 // 4, width // 2))
                for p in ("fp32", "bf16")}
    survey_images = capture(world, survey(city, np.random.default_rng(args.seed)))
    steps = {}
    for p in ("fp32", "bf16"):
        config = EpisodeConfig(map=city.name, policy="nerf-mi", nerf_profile=args.profile,
                               precision=p, device="cpu", seed=args.seed)
        nerf = nerf_belief(config, city).nerf
        for rgb, depth, pose in survey_images:
            nerf.observe(rgb, depth, pose)
        # 16 steps a call: each pays one occupancy refresh, as a step does on average
        steps[f"whole step, {p}"] = (lambda nerf=nerf: nerf.train(16)), nerf.members * 16
    try:
        compiled = torch.compile(mlp(width))
        variants[f"{layers} x {width}, fp32, compiled"] = step(compiled, False)
        variants[f"{layers} x {width}, bf16, compiled"] = step(compiled, True)
    except Exception as exc:  # noqa: BLE001 - no compiler here: say so, keep the rest
        print(f"torch.compile unavailable: {type(exc).__name__}: {exc}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for name, run in list(variants.items()):
            try:
                for _ in range(3):  # warm-up (and compilation)
                    run()
            except Exception as exc:  # noqa: BLE001
                print(f"{name}: failed ({type(exc).__name__}: {exc}), left out")
                del variants[name]
        for run, _ in steps.values():
            run()
        best = {name: float("inf") for name in (*variants, *steps)}
        for _ in range(args.rounds):
            for name, run in variants.items():
                best[name] = min(best[name], _thread_ms(run, 5))
            for name, (run, member_steps) in steps.items():  # per member, as the MLP rows
                best[name] = min(best[name], _thread_ms(run, 1) / member_steps)
    finally:
        torch.set_num_threads(threads)
    cpu = precision.cpu_info()
    print(f"\n== MLP forward + backward, {args.profile} ({in_dim} features in), {points} "
          f"points (one member's step), one thread, best of {args.rounds} rounds of 5, "
          f"thread CPU time; CPU {cpu['model']}, flags {' '.join(cpu['flags'])} ==")
    base = best[f"{layers} x {width}, fp32"]
    for name, ms in best.items():
        if name not in steps:
            print(f"  {name:28s} {ms:8.2f} ms  {base / ms:5.2f}x the {layers} x {width} fp32 MLP")
    narrow = f"{layers} x {width // 2}"
    for p in ("fp32", "bf16"):
        whole, mlp_ms = best[f"whole step, {p}"], best[f"{layers} x {width}, {p}"]
        print(f"  {p}: a member's whole training step (the survey's) {whole:.2f} ms, its MLP "
              f"{mlp_ms / whole:.0%} of it; with the {narrow} MLP the step would cost "
              f"{whole / (whole - mlp_ms + best[f'{narrow}, {p}']):.2f}x less")


def _thread_ms(run, repeats: int) -> float:
    """ms of this thread's CPU time per call of ``run``."""
    t0 = time.thread_time()
    for _ in range(repeats):
        run()
    return (time.thread_time() - t0) / repeats * 1e3


def occupancy(city, images, device: str) -> None:
    """Seen-space marking: the lattice of ~80 x 80 rays per image (cpu-fast) against
    marching every pixel's ray (the baseline), on the same survey images."""
    print(f"\n== seen-space marking ({len(images)} survey images, device {device}) ==")
    free = {}
    seconds = {}
    for name, rays_px in (("every pixel (baseline)", 100_000), ("80 x 80 lattice", 80)):
        base = get_profile("cpu-fast")
        cfg = dataclasses.replace(base, sampler=dataclasses.replace(base.sampler,
                                                                    occ_mark_rays_px=rays_px))
        nerf = NerfEnsemble(city_scene_box(city), cfg, device=device, map_name=city.name)
        t0 = time.perf_counter()
        for rgb, depth, pose in images:
            nerf.observe(rgb, depth, pose)
        seconds[name] = (time.perf_counter() - t0) / len(images)
        free[name] = ~nerf.occupancy.fine  # seen and empty, after the one-cell closure
    ref, ours = free["every pixel (baseline)"], free["80 x 80 lattice"]
    for name, s in seconds.items():
        print(f"{name:24s} {s:6.3f} s per image")
    print(f"ratio {seconds['every pixel (baseline)'] / seconds['80 x 80 lattice']:.1f}x; the "
          f"lattice finds {float((ours & ref).sum() / ref.sum()):.1%} of the baseline's free "
          f"space (and {int((ours & ~ref).sum())} cells it does not)")


def kernels_part(city, images, rounds: int) -> None:
    """The plane encoding's forward, its backward into the tables' RowGrads, and lazy Adam
    on the rows a step touched: the CPU kernels against the torch path (what other
    devices run, ``kernels.enabled = False``), on one member's batch of a survey step."""
    from activescout.nerf import kernels
    from activescout.nerf.optim import LazyAdam

    nerf = NerfEnsemble(city_scene_box(city), get_profile("cpu-fast"), device="cpu", seed=0,
                        map_name=city.name)
    for rgb, depth, pose in images:
        nerf.observe(rgb, depth, pose)
    nerf.train(2)
    field, batch = nerf.fields[0], nerf.trainer._draw(0, nerf.buffer)
    enc = field.encoding
    points = (batch["origins"][:, None] + batch["t_s"][..., None]
              * batch["directions"][:, None]).reshape(-1, 3)
    points = torch.cat([points, batch["free_points"]])
    points = points[field._spatial_order(points)]
    upstream = torch.randn(len(points), enc.out_dim, generator=torch.Generator().manual_seed(0))
    tables = list(enc.parameters())
    adam = LazyAdam([{"params": tables, "lr": 1e-3}], betas=(0.9, 0.99), eps=1e-15,
                    row_grads=enc.row_grads)

    def forward():
        with torch.no_grad():
            enc(points)

    def backward():
        enc(points).backward(upstream)
        adam.zero_grad()  # clears the RowGrads

    def lazy_adam():
        enc(points).backward(upstream)
        adam.step()

    print(f"\n== CPU kernels vs torch ({len(points)} points of one cpu-fast member's step, "
          f"best of {rounds * 5}, torch threads {torch.get_num_threads()}) ==")
    rows = []
    for name, fn in (("plane encoding, forward", forward),
                     ("plane encoding, forward + backward into RowGrads", backward),
                     ("forward + backward + lazy Adam on the touched rows", lazy_adam)):
        ms = {}
        for impl in ("torch", "kernels"):
            kernels.enabled = impl == "kernels"
            try:
                fn()  # compile, warm caches
                best = float("inf")
                for _ in range(rounds * 5):
                    t0 = time.perf_counter()
                    fn()
                    best = min(best, time.perf_counter() - t0)
            finally:
                kernels.enabled = True
            ms[impl] = best * 1e3
        rows.append((name, ms))
    for name, ms in rows:
        print(f"{name:52s} torch {ms['torch']:7.2f} ms  kernels {ms['kernels']:7.2f} ms  "
              f"ratio {ms['torch'] / ms['kernels']:5.1f}x")


def floaters(nerf) -> str:
    """Seen cells clear of surfaces (a camera saw through them) where the occupancy
    grid's density estimate is above its threshold: space the renderer evaluates and the
    field should have emptied."""
    grid = nerf.occupancy
    return (f"{len(grid.floater_cells())} of {len(grid.clear_cells())} seen clear cells "
            f"dense")


def with_free_space_weight(cfg, weight: float | None):
    """``cfg`` with its free-space loss weight replaced (None: as it is)."""
    if weight is None:
        return cfg
    return dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer,
                                                                free_space_weight=weight))


def quality(city, world, rng, args) -> None:
    cfg = with_free_space_weight(get_profile(args.profile), args.free_space_weight)
    cfg = with_precision(cfg, precision.resolve(args.precision, args.device))
    clock = CLOCKS[args.clock]
    print(f"\n== quality: {city.name} survey, profile {cfg.name}, device {args.device}, "
          f"MLP {'bf16' if cfg.trainer.bf16 else 'fp32'}, "
          f"budget per phase {args.phase_seconds:.0f} s ({args.clock} clock) or "
          f"{args.phase_steps} steps; free-space loss weight "
          f"{cfg.trainer.free_space_weight} ==")
    nerf = NerfEnsemble(city_scene_box(city), cfg, device=args.device, seed=args.seed,
                        map_name=city.name)
    phases = [("survey", survey(city, rng)), ("+extra views", extra_poses(city, rng))]
    total_train_s = 0.0
    for name, poses in phases:
        for rgb, depth, pose in capture(world, poses):
            nerf.observe(rgb, depth, pose)
        probe = [nerf.n_images - 1 - i for i in range(0, 20, 5)]  # 4 of the 20 most recent
        start, steps, marks = clock(), 0, []
        next_mark = args.phase_seconds / args.marks
        while True:
            chunk = args.chunk_steps if args.phase_steps <= 0 else min(
                args.chunk_steps, args.phase_steps - steps)
            if chunk <= 0:
                break
            stats = nerf.train(chunk)
            steps += chunk
            elapsed = clock() - start - sum(m[3] for m in marks)
            if args.phase_steps <= 0 and elapsed >= next_mark:
                t0 = clock()
                if args.psnr_pixels:  # the metric itself, sampled: as cheap as 4 views
                    p = nerf.psnr(20, pixels=args.psnr_pixels)
                else:
                    views = [(nerf.buffer.rgb[i].cpu().numpy().reshape(
                        cfg.image_px, cfg.image_px, 3), nerf.buffer.poses[i]) for i in probe]
                    p = nerf.psnr(views)
                marks.append((elapsed, steps, p, clock() - t0))
                which = "20 recent, sampled" if args.psnr_pixels else "4 recent"
                print(f"  {name}: {elapsed:6.1f} s training, {steps:5d} steps, PSNR({which}) "
                      f"{p:5.2f} dB, loss {stats['loss']:.4f} (rgb {stats['rgb_l1']:.4f}, "
                      f"depth {stats['depth_l1']:.4f} x {stats['depth_weight']:.2f})")
                next_mark += args.phase_seconds / args.marks
            if args.phase_steps <= 0 and elapsed >= args.phase_seconds:
                break
        train_s = clock() - start - sum(m[3] for m in marks)
        total_train_s += train_s
        t0 = time.perf_counter()
        p20 = nerf.psnr(20, pixels=args.psnr_pixels or None)
        print(f"phase {name!r}: {nerf.n_images} images, {steps} steps, {train_s:.1f} s "
              f"training -> PSNR on the 20 most recent images {p20:.2f} dB "
              f"(evaluation {time.perf_counter() - t0:.1f} s); {floaters(nerf)}")
    print(f"total training time {total_train_s:.1f} s ({args.clock} clock)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=["all", "throughput", "quality", "occupancy", "kernels",
                                       "episode", "step", "mlp"],
                    default="all")
    ap.add_argument("--map", default="philly_cc")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--profile", default="cpu-fast")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: the cores)")
    # 16 = the profiles' occ_update_every: every round pays one occupancy refresh, as a
    # step does on average (12 let the best round be one without)
    ap.add_argument("--throughput-steps", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--psnr-pixels", type=int, default=0,
                    help="score PSNR on this many random pixels per image (0: whole images)")
    ap.add_argument("--throughput-rays", type=int, default=1024,
                    help="rays per member and step for the throughput part")
    ap.add_argument("--phase-seconds", type=float, default=30.0)
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="what the phase budget counts: wall time, or this process's CPU "
                         "time (with --threads 1, the wall time of a quiet machine: a budget "
                         "that holds while other jobs share the cores)")
    ap.add_argument("--phase-steps", type=int, default=0, help="steps per phase (0: time)")
    ap.add_argument("--chunk-steps", type=int, default=25)
    ap.add_argument("--marks", type=int, default=3)
    ap.add_argument("--free-space-weight", type=float, default=None,
                    help="override the profiles' free-space loss weight (0: off; every "
                         "variant of the throughput part gets the same)")
    ap.add_argument("--precision", choices=precision.PRECISIONS, default="auto",
                    help="the MLP's dtype in every throughput row but the baseline (fp32) and "
                         "the two cpu-fast rows of each precision), and of the quality part")
    ap.add_argument("--episode-images", type=int, default=1230,
                    help="the episode part's final buffer (an episode's: 30 + 40 x 30)")
    ap.add_argument("--episode-phases", type=int, default=4)
    ap.add_argument("--episode-steps", type=int, default=0,
                    help="training steps per phase of the episode part (0: the profile's)")
    ap.add_argument("--episode-views", type=int, default=120,
                    help="distinct views rendered for the episode part, replayed in turn")
    ap.add_argument("--episode-psnr", action="store_true",
                    help="after each phase of the episode part also the PSNR of the 20 "
                         "newest images, on the belief's sampled pixels and whole (20 whole "
                         "320 px renders: many minutes a phase on 2 cores)")
    ap.add_argument("--step-train", type=int, default=None,
                    help="training steps of the step part between marking and the renders, "
                         "as an episode trains there (default: the profile's steps per "
                         "phase; 0: the model trained on the survey only)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    threads = args.threads or len(os.sched_getaffinity(0))
    torch.set_num_threads(threads)
    from activescout.maps import load_city
    from activescout.sim import World

    city = load_city(args.map)
    cfg = get_profile(args.profile)
    world = World(city, Intrinsics(cfg.image_px, cfg.image_px, cfg.hfov_deg))
    rng = np.random.default_rng(args.seed)
    print(f"torch {torch.__version__}, {threads} threads, device {args.device}, "
          f"map {city.name} ({len(city.buildings)} buildings), python {sys.version.split()[0]}")
    if args.part in ("all", "throughput"):
        t0 = time.perf_counter()
        images = capture(world, survey(city, np.random.default_rng(args.seed)))
        print(f"captured {len(images)} survey images in {time.perf_counter() - t0:.1f} s")
        throughput(city, images, args.device, args.throughput_steps, args.rounds, args.seed,
                   args.throughput_rays, args.free_space_weight, args.precision)
    if args.part in ("all", "kernels"):
        kernels_part(city, capture(world, survey(city, np.random.default_rng(args.seed))),
                     args.rounds)
    if args.part in ("all", "occupancy"):
        occupancy(city, capture(world, survey(city, np.random.default_rng(args.seed))),
                  args.device)
    if args.part in ("all", "quality"):
        quality(city, world, rng, args)
    if args.part == "episode":
        episode_part(city, World(city, Intrinsics(320, 320, cfg.hfov_deg)), args)
    if args.part == "step":
        step_part(city, World(city, Intrinsics(320, 320, cfg.hfov_deg)), args)
    if args.part == "mlp":
        mlp_part(city, world, args)


if __name__ == "__main__":
    main()
