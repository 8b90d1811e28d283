"""Visibility over the height field: exact geometry, against a dense march, against the
render path and per-cell ray casts on both bundled cities."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from activescout.camera import Intrinsics, yaw_turn
from activescout.errors import UserError
from activescout.maps.city import HeightField
from activescout.maps.synthetic import box_city
from activescout.sim import World
from activescout.sim.heightfield import HeightFieldVisibility, block_max
from activescout.sim.raycast import RayVisibility
from activescout.sim.shading import split_ground
from activescout.sim.visibility import in_view, within_range

WALL = (40.0, -10.0, 60.0, 10.0, 20.0)  # x0, y0, x1, y1, height: 20 m tall, 20 m thick
WIDE = Intrinsics(64, 64, 170.0)  # a view that has nearly everything ahead in it


@pytest.fixture(scope="module")
def wall_world():
    return World(box_city([WALL]))


def _sees(world, camera_m, point_m, tolerance_m=0.0):
    """Whether ``point_m`` is seen from ``camera_m`` looking straight at it."""
    offset = np.subtract(point_m, camera_m)
    yaw = np.rad2deg(np.arctan2(offset[1], offset[0]))
    pitch = np.rad2deg(np.arctan2(offset[2], np.hypot(offset[0], offset[1])))
    vis = HeightFieldVisibility(world.city.heights)
    pose = np.array([[[*camera_m, yaw, pitch]]])
    return bool(vis.visible(pose, np.array([point_m]), WIDE, tolerance_m=tolerance_m)[0, 0])


def test_wall_hides_what_is_behind_it_up_to_its_shadow_line(wall_world):
    camera = (0.0, 0.0, 30.0)
    # Behind the wall the shadow is the line from the camera over the wall's far top
    # edge (x = 60, z = 20): z = 30 - x / 6, 18.3 m at x = 70, 5 m at x = 150. (The
    # raster moves the edges by up to 1 m; every point is clear of that.)
    assert not _sees(wall_world, camera, (70.0, 0.0, 17.0))
    assert _sees(wall_world, camera, (70.0, 0.0, 19.5))
    assert not _sees(wall_world, camera, (130.0, 0.0, 6.0))
    assert _sees(wall_world, camera, (160.0, 0.0, 6.0))
    assert _sees(wall_world, camera, (70.0, 20.0, 5.0))  # beside the wall
    assert _sees(wall_world, camera, (30.0, 0.0, 1.0))  # in front of it
    assert not _sees(wall_world, camera, (50.0, 0.0, 10.0))  # inside it
    assert not _sees(wall_world, camera, (50.0, 0.0, 10.0), tolerance_m=5.0)  # 10 m deep
    # a point 3 m inside the wall's face is seen with a tolerance past that depth
    assert not _sees(wall_world, camera, (43.0, 0.0, 10.0))
    assert _sees(wall_world, camera, (43.0, 0.0, 10.0), tolerance_m=6.0)
    assert _sees(wall_world, (0.0, 0.0, 150.0), (70.0, 0.0, 5.0))  # from higher up


def test_frustum_and_range_are_those_of_in_view(wall_world):
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-200, 200, 3000), rng.uniform(-200, 200, 3000),
                              np.full(3000, 5.0)])
    flat = HeightField((-1000.0, -1000.0), 2.0, np.zeros((1000, 1000)))  # nothing occludes
    vis = HeightFieldVisibility(flat)
    k = Intrinsics(96, 64, 90.0)
    for pose in ([0.0, 0.0, 50.0, 30.0, -40.0], [10.0, -20.0, 80.0, -120.0, -70.0]):
        got = vis.visible(np.array([[pose]]), points, k, max_range_m=150.0)[0]
        want = in_view(points, np.array(pose), k)[0] & within_range(points, pose, 150.0)
        assert want.sum() > 100
        assert (got != want).sum() <= 2  # a point on the image border may round either way


def _dense_reference(heights, camera_m, points_m, step_texels=0.02):
    """Line of sight by sampling each segment every ``step_texels`` texels."""
    length = np.linalg.norm((points_m - camera_m)[:, :2], axis=1) / heights.resolution_m
    n = int(np.ceil(length.max() / step_texels)) + 2
    t = np.linspace(0.0, 1.0, n)
    along = camera_m - points_m
    x, y, z = (points_m[:, k, None] + t * along[:, k, None] for k in range(3))
    return np.all(z >= heights.top_at(np.stack([x, y], axis=-1)), axis=1)


def test_line_of_sight_matches_a_dense_march_on_random_blocks():
    rng = np.random.default_rng(3)
    top = np.where(rng.random((60, 70)) < 0.04, rng.uniform(2, 40, (60, 70)), 0.0)
    heights = HeightField((-70.0, -60.0), 2.0, top)
    vis = HeightFieldVisibility(heights, block=4)
    down = Intrinsics(32, 32, 170.0)
    for camera in ([0.0, 0.0, 45.0], [-50.0, 30.0, 25.0], [60.0, -50.0, 41.0]):
        points = np.column_stack([rng.uniform(-80, 80, 1500), rng.uniform(-70, 70, 1500),
                                  rng.uniform(0.5, 20, 1500)])
        points = points[points[:, 2] >= heights.top_at(points[:, :2])]  # in free space
        pose = np.array([*camera, 0.0, -90.0])
        got = vis.visible(pose[None, None], points, down)[0]
        want = _dense_reference(heights, np.array(camera), points)
        want &= in_view(points, pose, down)[0]
        assert 0.2 < want.mean() < 0.95  # both outcomes are common
        # the dense march misses corners cut by less than its step: a handful at most
        assert (got != want).sum() <= 3


def test_block_max_pads_and_pools():
    top = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(block_max(top, 2), [[5.0, 7.0], [9.0, 11.0]])


def test_turn_is_the_union_of_its_headings(wall_world):
    poses = np.array([[0.0, 0.0, 30.0, 10.0, -30.0], [-100.0, 50.0, 60.0, 45.0, -45.0]])
    turn = wall_world.visible_cells_turn(poses, n_yaws=4)
    one_by_one = wall_world.visible_cells(yaw_turn(poses, 4)).any(axis=1)
    np.testing.assert_array_equal(turn, one_by_one)
    assert turn.shape == (2, wall_world.city.grid.n_cells)


def test_unknown_method_is_refused(wall_world):
    with pytest.raises(UserError, match="heightfield, render"):
        wall_world.visible_cells(np.array([0.0, 0.0, 30.0, 0.0, -30.0]), method="voxels")
    with pytest.raises(UserError, match="unknown visibility method"):
        World(box_city([WALL]), visibility="raster")


# --- the bundled cities: against the render path and the ray casts -----------------------

def _bundled(name):
    if importlib.util.find_spec("activescout.maps.pipeline") is None:
        pytest.skip("bundled maps need activescout.maps.pipeline")
    from activescout.maps import load_city

    return World(load_city(name))


def _candidates(world, n, rng):
    """Free positions at waypoint altitudes, pitched about the survey pitch, as the planner
    samples them."""
    scene = world.city.scene
    (x0, x1), (y0, y1), (z0, z1) = scene.grid_x_m, scene.grid_y_m, scene.waypoint_altitude_m
    poses = []
    while len(poses) < n:
        pose = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(z0, z1),
                         rng.uniform(-180, 180), scene.survey_pitch_deg + rng.uniform(-10, 10)])
        if world.is_free(pose[:3]):
            poses.append(pose)
    return np.array(poses)


def agreement_in_view(world, poses, n_yaws=4):
    """Fraction of (pose, cell) pairs in view and in detection range of some heading of a
    pose's yaw turn on which the height field and the render agree, and the two counts
    of cells seen."""
    r = world.detection_range_m
    hf = world.visible_cells_turn(poses, n_yaws, max_range_m=r, method="heightfield")
    rd = world.visible_cells_turn(poses, n_yaws, max_range_m=r, method="render")
    k = world.visibility_intrinsics
    in_fov = np.stack([
        np.any([in_view(world.cell_points_m, q, k)[0] for q in views], axis=0)
        & within_range(world.cell_points_m, views[0], r)
        for views in yaw_turn(poses, n_yaws)])
    return float((hf == rd)[in_fov].mean()), int(hf.sum()), int(rd.sum())


@pytest.mark.slow  # ~30 s a city; the fast loop keeps the dense march on random blocks
@pytest.mark.parametrize("name", ["philly_cc", "nyc_stuy"])
def test_bundled_city_agrees_with_the_render_and_the_ray_casts(name):
    world = _bundled(name)
    rng = np.random.default_rng(20)
    poses = _candidates(world, 24, rng)
    agreement, seen_hf, seen_render = agreement_in_view(world, poses)
    assert seen_render > 5000  # a real sample: thousands of cells seen
    # measured 98.9 % (philly_cc), 99.1 % (nyc_stuy); where the two differ the ray casts
    # side more often with the height field (bench/bench_sim.py), and in a yaw turn's
    # union the render's extra cells add up to ~3 % more cells seen
    assert agreement >= 0.985
    assert 0.9 * seen_render < seen_hf <= seen_render
    # Against per-cell ray casts (the mesh itself) the height field is about as close as
    # the render: 99.5 / 99.3 % against 99.1 / 99.5 % on the same 1600 / 1543 cells.
    ray = RayVisibility(split_ground(world.city.mesh)[0])
    k = world.visibility_intrinsics
    views = poses[:8]
    hf = world.visible_cells(views, method="heightfield")
    rd = world.visible_cells(views, method="render")
    hits = np.zeros(3)
    for pose, h, r in zip(views, hf, rd, strict=True):
        idx = np.flatnonzero(in_view(world.cell_points_m, pose, k)[0])
        idx = rng.choice(idx, min(200, len(idx)), replace=False)
        ref = ray.visible(pose, k, world.cell_points_m[idx])[0]
        hits += [(ref == h[idx]).sum(), (ref == r[idx]).sum(), len(idx)]
    assert hits[2] >= 1200
    assert hits[0] / hits[2] >= 0.99
    assert hits[0] >= hits[1] - 0.003 * hits[2]


@pytest.mark.slow  # ~5 s a city
@pytest.mark.parametrize("name", ["philly_cc", "nyc_stuy"])
def test_bundled_city_sprite_kernel_agrees_with_the_view_by_view_test(name):
    """The planner's and the miss update's sprite cells (one kernel call) against the
    detector's own test, view by view: measured 100 % (philly_cc) and 99.999 % (nyc_stuy,
    one cell of 30 views) of the free cells."""
    world = _bundled(name)
    poses = _candidates(world, 12, np.random.default_rng(21))
    free = ~world.city.grid.inside_building
    kernel = world.sprite_cells(poses)[:, free]
    by_view = np.stack([world.sprite_points_visible(pose, world.cell_points_m[free])
                        for pose in poses])
    assert by_view.sum() > 1000
    assert (kernel == by_view).mean() >= 0.9999
