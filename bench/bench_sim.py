"""Time the simulator on a bundled city, each figure against a baseline of the same run.

    python bench/bench_sim.py [--map philly_cc] [--positions 100] [--baseline-views 2]
    python bench/bench_sim.py --sprite-only   # part 5 alone

1. RGB-D 320 x 320: `World.render` (sun baked into vertex colours, flat pass) against
   pyrender's own lit render of the same mesh (a DirectionalLight + ambient, PBR shader).
2. `visible_cells` for one pose: the render path's low-res depth render, and what it
   adds beyond it (projection of every cell centre + depth compare); the height-field
   path (`sim/heightfield.py`, the default) against it, with the ratio.
3. The planner's load: the yaw-turn union (4 headings) for `--positions` candidates by
   the height field and by the render, against the straightforward baseline, one trimesh
   ray per in-view cell per view (`sim/raycast.py`), timed on a sample of rays of
   `--baseline-views` views and scaled to all their in-view cells and to the same number
   of views; the agreement of each with the rays on the sampled in-view cells, and of
   the height field with the render on every in-view cell of the unions, is printed.
4. Resolution of the visibility render: time of the union and agreement, per size.
5. The sprite's cells (`filter_sees` / `planner_sees = "sprite"`): the one-call kernel
   (`HeightFieldVisibility.sprite_visible`) against the detector's own test view by view
   (`World.sprite_points_visible`), with their agreement, and the kernel's yaw-turn union
   for the planner's candidates against the 1 px union of the same run.

Targets of issue 3 on a 2-core machine: >= 20 frames/s; < 10 ms beyond the render;
< 3 s for the union of 100 candidates. The machine is shared, so read the ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from activescout.camera import Intrinsics, pose_to_matrix, yaw_turn
from activescout.maps import load_city
from activescout.nerf.precision import cpu_info
from activescout.sim import World
from activescout.sim.headless import pyrender, shared_renderer
from activescout.sim.raycast import RayVisibility
from activescout.sim.shading import split_ground
from activescout.sim.visibility import in_view, visible_in_depth, within_range
from activescout.sim.world import VISIBILITY_METHODS

FPS_TARGET, BEYOND_RENDER_MS, TURN_TARGET_S = 20.0, 10.0, 3.0


def candidate_poses(world: World, n: int, rng: np.random.Generator) -> np.ndarray:
    """Free positions at waypoint altitudes, pitched about the survey pitch, as a planner
    samples them."""
    scene = world.city.scene
    (x0, x1), (y0, y1), (z0, z1) = scene.grid_x_m, scene.grid_y_m, scene.waypoint_altitude_m
    poses = np.zeros((0, 5))
    while len(poses) < n:
        batch = np.column_stack([rng.uniform(x0, x1, 4 * n), rng.uniform(y0, y1, 4 * n),
                                 rng.uniform(z0, z1, 4 * n), rng.uniform(-180, 180, 4 * n),
                                 scene.survey_pitch_deg + rng.uniform(-10, 10, 4 * n)])
        poses = np.concatenate([poses, batch[world.is_free(batch[:, :3])]])
    return poses[:n]


def best_of(fn, repeats: int) -> float:
    """Fastest of ``repeats`` wall-clock timings (seconds): the least disturbed by load."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def bench_rgbd(world: World, poses: np.ndarray, repeats: int) -> None:
    world.render(poses[0])
    ours = best_of(lambda: [world.render(p) for p in poses], repeats) / len(poses)
    cpu_start = time.process_time()
    for p in poses:
        world.render(p)
    cpu = (time.process_time() - cpu_start) / len(poses)
    lit = pyrender.Scene(ambient_light=(0.35, 0.35, 0.35), bg_color=(0.62, 0.75, 0.9, 1.0))
    lit.add(pyrender.Mesh.from_trimesh(world.city.mesh, smooth=False))
    lit.add(pyrender.DirectionalLight(intensity=3.0), pose=_look(world.sun.towards_sun))
    k = world.intrinsics
    cam = lit.add(pyrender.IntrinsicsCamera(k.focal_px, k.focal_px, k.cx_px, k.cy_px,
                                            znear=0.5, zfar=5000.0))
    def lit_renders() -> None:
        renderer = shared_renderer(k.width_px, k.height_px)
        for p in poses:
            lit.set_pose(cam, pose_to_matrix(p))
            renderer.render(lit)

    lit_renders()
    base = best_of(lit_renders, repeats) / len(poses)
    print(f"RGB-D {k.width_px}x{k.height_px}: {1 / ours:.1f} frames/s ({1e3 * ours:.1f} ms "
          f"wall, {1e3 * cpu:.1f} ms CPU; target >= {FPS_TARGET:.0f}); pyrender lit baseline "
          f"{1 / base:.1f} frames/s; ratio {base / ours:.1f}x")


def _look(direction: np.ndarray) -> np.ndarray:
    """A light pose whose -z axis points along -direction (light travels away from sun)."""
    z = direction / np.linalg.norm(direction)
    x = np.cross([0.0, 0.0, 1.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, np.cross(z, x), z
    return m


def bench_one_pose(world: World, poses: np.ndarray, repeats: int) -> None:
    k = world.visibility_intrinsics
    depths = world.render_depth(poses, k)
    render_s = best_of(lambda: world.render_depth(poses, k), repeats) / len(poses)
    points = world.cell_points_m

    def compare() -> None:
        for pose, depth in zip(poses, depths, strict=True):
            visible_in_depth(depth, pose, k, points)

    beyond_s = best_of(compare, repeats) / len(poses)
    whole_s = best_of(lambda: world.visible_cells(poses, method="render"), repeats) / len(poses)
    print(f"visible_cells, one pose ({len(points)} cells, {k.width_px}x{k.height_px} depth): "
          f"{1e3 * whole_s:.2f} ms in all; its depth render alone {1e3 * render_s:.2f} ms; "
          f"projection + compare {1e3 * beyond_s:.2f} ms beyond the render "
          f"(target < {BEYOND_RENDER_MS:.0f} ms)")
    range_m = world.detection_range_m
    world.visible_cells(poses[:2], max_range_m=range_m, method="heightfield")  # compile
    height_s = best_of(lambda: world.visible_cells(
        poses, max_range_m=range_m, method="heightfield"), repeats) / len(poses)
    ranged_s = best_of(lambda: world.visible_cells(
        poses, max_range_m=range_m, method="render"), repeats) / len(poses)
    print(f"  within detection range ({range_m:.0f} m, as an episode step asks): height field "
          f"{1e3 * height_s:.2f} ms, render {1e3 * ranged_s:.2f} ms; "
          f"ratio {ranged_s / height_s:.1f}x")


def bench_turn(world: World, poses: np.ndarray, baseline_views: int, sample: int,
               repeats: int, sizes: list[int]) -> None:
    n_views = 4 * len(poses)
    range_m = world.detection_range_m
    times = {}
    for method in VISIBILITY_METHODS:
        def turn(method=method):
            return world.visible_cells_turn(poses, max_range_m=range_m, method=method)

        world.visible_cells_turn(poses[:2], method=method)  # warm up (and compile)
        wall = best_of(turn, repeats)
        cpu_start = time.process_time()
        union = turn()
        cpu = time.process_time() - cpu_start  # all threads of this process: robust to load
        times[method] = (wall, cpu, union)
    (hf_s, hf_cpu, hf_union), (ours, cpu, union) = times["heightfield"], times["render"]
    # The baseline on the first candidates' turns: rays to a sample of each view's in-view
    # cells, timed and scaled by the view's in-view count (ray cost is per ray).
    views = yaw_turn(poses[:max(1, -(-baseline_views // 4))], 4).reshape(-1, 5)
    views = views[:baseline_views]
    ray = RayVisibility(split_ground(world.city.mesh)[0])
    k = world.visibility_intrinsics
    points = world.cell_points_m
    rng = np.random.default_rng(1)
    picked, reference, baseline_s = [], [], 0.0
    for view in views:
        idx = np.flatnonzero(in_view(points, view, k)[0])
        chosen = rng.choice(idx, min(sample, len(idx)), replace=False)
        start = time.perf_counter()
        reference.append(ray.visible(view, k, points[chosen])[0])
        baseline_s += (time.perf_counter() - start) * len(idx) / max(len(chosen), 1)
        picked.append(chosen)
    per_view = baseline_s / len(views)
    baseline = per_view * n_views
    in_turn = np.stack([
        np.any([in_view(points, q, k)[0] for q in turn_views], axis=0)
        & within_range(points, turn_views[0], range_m)
        for turn_views in yaw_turn(poses, 4)])
    print(f"yaw-turn union within {range_m:.0f} m, {len(poses)} candidates x 4 headings: "
          f"height field {hf_s:.3f} s wall ({hf_cpu:.3f} s CPU), render {ours:.2f} s wall "
          f"({cpu:.2f} s CPU; target < {TURN_TARGET_S:.0f} s): ratio {ours / hf_s:.0f}x; "
          f"they agree on {(hf_union == union)[in_turn].mean():.4f} of the {in_turn.sum()} "
          f"in-view (candidate, cell) pairs, {(hf_union == union).mean():.4f} of all; cells "
          f"seen {hf_union.sum()} and {union.sum()}")
    print(f"  per-cell trimesh ray casts {per_view:.1f} s per view (timed on "
          f"{sum(map(len, picked))} rays of {len(views)} views, scaled to their in-view "
          f"cells) -> {baseline:.0f} s for {n_views} views; ratio {baseline / ours:.0f}x "
          f"the render, {baseline / hf_s:.0f}x the height field")
    ref = np.concatenate(reference)
    got = np.concatenate([f[c] for f, c in zip(
        world.visible_cells(views, method="heightfield"), picked, strict=True)])
    print(f"  {'px':>4} {'union s':>8} {'agree (in-view sample)':>23} {'IoU of visible':>15}")
    print(f"  {'hf':>4} {hf_s:>8.3f} {(got == ref).mean():>23.4f} "
          f"{(got & ref).sum() / max((got | ref).sum(), 1):>15.3f}")
    for px in sizes:
        kk = world.intrinsics.scaled(px)
        t = best_of(lambda kk=kk: world.visible_cells_turn(
            poses, intrinsics=kk, method="render"), 1)
        fast = world.visible_cells(views, kk, method="render")
        got = np.concatenate([f[c] for f, c in zip(fast, picked, strict=True)])
        iou = (got & ref).sum() / max((got | ref).sum(), 1)
        print(f"  {px:>4} {t:>8.2f} {(got == ref).mean():>23.4f} {iou:>15.3f}")


def bench_sprite(world: World, poses: np.ndarray, views: int, repeats: int) -> None:
    free = ~world.city.grid.inside_building
    points = world.cell_points_m[free]
    one = poses[:views]
    kernel_s = best_of(lambda: world.sprite_cells(one), repeats)
    start = time.perf_counter()
    by_view = np.stack([world.sprite_points_visible(pose, points) for pose in one])
    by_view_s = time.perf_counter() - start
    agree = (world.sprite_cells(one)[:, free] == by_view).mean()
    print(f"sprite cells, {views} views: kernel {1e3 * kernel_s / views:.1f} ms a view, view "
          f"by view {1e3 * by_view_s / views:.1f} ms: ratio {by_view_s / kernel_s:.1f}x; "
          f"they agree on {agree:.5f} of the free cells")
    sprite_s = best_of(lambda: world.sprite_cells(poses, n_yaws=4), repeats)
    point_s = best_of(lambda: world.visible_cells_turn(poses, n_yaws=4), repeats)
    seen = world.sprite_cells(poses, n_yaws=4).sum(), world.visible_cells_turn(poses).sum()
    print(f"  yaw-turn union, {len(poses)} candidates x 4 headings: sprite {sprite_s:.3f} s, "
          f"1 px {point_s:.3f} s (ratio {sprite_s / point_s:.1f}x); cells seen {seen[0]} "
          f"and {seen[1]} ({seen[0] / max(seen[1], 1):.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--positions", type=int, default=100)
    parser.add_argument("--baseline-views", type=int, default=4)
    parser.add_argument("--baseline-rays", type=int, default=150, help="per baseline view")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", default="64,96,128", help="visibility sizes to compare")
    parser.add_argument("--sprite-only", action="store_true", help="only part 5")
    args = parser.parse_args()
    city = load_city(args.map)
    world = World(city, Intrinsics())
    rng = np.random.default_rng(0)
    poses = candidate_poses(world, max(args.positions, args.frames), rng)
    print(f"map {args.map}: {len(city.mesh.faces)} triangles, {city.grid.n_cells} cells; "
          f"visibility renders {world.visibility_intrinsics.width_px} px; height field "
          f"{city.heights.top_m.shape[1]} x {city.heights.top_m.shape[0]} texels of "
          f"{city.heights.resolution_m:.0f} m; CPU {cpu_info()['model']}")
    if args.sprite_only:
        bench_sprite(world, poses[:args.positions], args.frames, args.repeats)
        return
    bench_rgbd(world, poses[:args.frames], args.repeats)
    bench_one_pose(world, poses[:args.frames], args.repeats)
    bench_turn(world, poses[:args.positions], args.baseline_views, args.baseline_rays,
               args.repeats,
               [int(s) for s in args.sizes.split(",") if s])
    bench_sprite(world, poses[:args.positions], args.frames, args.repeats)


if __name__ == "__main__":
    main()
