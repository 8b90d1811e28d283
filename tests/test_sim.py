"""The simulator, with real headless renders: geometry, conventions, detection, visibility."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from shapely.geometry import LineString, Point

from activescout.camera import (
    SKY_DEPTH_M,
    Intrinsics,
    matrix_to_pose,
    pose_to_matrix,
    project_points,
    world_rays,
    yaw_turn,
)
from activescout.errors import UserError
from activescout.maps.synthetic import box_city
from activescout.sim import TARGET_COLOURS, InvalidPoseError, World
from activescout.sim.raycast import RayVisibility
from activescout.sim.shading import Sun, split_ground, sun_shaded
from activescout.sim.visibility import in_view, sprite_points
from activescout.sim.world import VISIBILITY_METHODS

# A wall facing the origin 40 m east (x = 40, y in [-10, 10], 20 m tall), a box to the
# north-east, and a tall tower that hides what lies east of it.
WALL = (40.0, -10.0, 60.0, 10.0, 20.0)
NORTH_EAST = (60.0, 30.0, 70.0, 40.0, 20.0)
TOWER = (-80.0, 60.0, -60.0, 100.0, 90.0)


@pytest.fixture(scope="module")
def world():
    return World(box_city([WALL, NORTH_EAST, TOWER]), detect_rule="point")


def test_box_covers_expected_pixels_with_exact_depth(world):
    # Camera 10 m up at the origin looking east: the wall's face (20 x 20 m at 40 m)
    # spans 160 px * 20 / 40 = 80 px each way, from column 120 and row 120.
    depth = world.render_depth(np.array([0.0, 0.0, 10.0, 0.0, 0.0]))
    on_wall = np.abs(depth - 40.0) < 0.03
    rows, cols = np.nonzero(on_wall)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (120, 199, 120, 199)
    assert on_wall.sum() == 80 * 80
    assert np.abs(depth[125:195, 125:195] - 40.0).max() < 0.02
    rgb, depth_rgbd = world.render(np.array([0.0, 0.0, 10.0, 0.0, 0.0]))
    assert rgb.shape == (320, 320, 3) and rgb.dtype == np.uint8
    assert depth_rgbd.dtype == np.float32
    assert np.abs(depth_rgbd[125:195, 125:195] - 40.0).max() < 0.05
    assert depth_rgbd[10, 160] == SKY_DEPTH_M  # above the wall: sky


def test_pose_round_trip():
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-500, 500, (50, 3)), rng.uniform(-180, 180, 50),
                             rng.uniform(-89, 89, 50)])
    back = matrix_to_pose(pose_to_matrix(poses))
    np.testing.assert_allclose(back, poses, atol=1e-9)


def test_yaw_zero_east_ninety_north_pitch_down(world):
    centre = (160, 160)
    east = world.render_depth(np.array([0.0, 0.0, 10.0, 0.0, 0.0]))
    assert east[centre] == pytest.approx(40.0, abs=0.03)
    # Facing east, the north-east box lies left of centre (north is to the left): its
    # corners (60, 40) and (70, 30) project to u = 160 - 160 * y / x = 53.3 and 91.4.
    upper = east[:150]  # above the horizon: only the wall and that box
    ne_cols = np.nonzero(((upper > 45.0) & (upper < 80.0)).any(axis=0))[0]
    np.testing.assert_array_equal(ne_cols, np.arange(53, 91))
    north = world.render_depth(np.array([65.0, 0.0, 10.0, 90.0, 0.0]))
    assert north[centre] == pytest.approx(30.0, abs=0.03)  # the box's south face, y = 30
    west = world.render_depth(np.array([0.0, 0.0, 10.0, 180.0, 0.0]))
    assert west[centre] == SKY_DEPTH_M  # nothing west at the horizon
    world.set_targets([[0.0, 0.0, 4.0]])  # an 8 m box below the camera: top at z = 8
    try:
        _, down = world.render(np.array([0.0, 0.0, 30.0, 0.0, -90.0]))
        assert down[centre] == pytest.approx(22.0, abs=0.05)
    finally:
        world.set_targets(np.zeros((0, 3)))
    # Looking north 30 deg down from 30 m: the ground, z-depth 30 / sin 30 = 60 m on the
    # axis; at the pixel centre (half a pixel off the axis) the ray through it says exactly.
    slant_pose = np.array([0.0, -100.0, 30.0, 90.0, -30.0])
    slant = world.render_depth(slant_pose)
    origins, directions = world_rays(slant_pose, world.intrinsics)
    expected = -origins[centre][2] / directions[centre][2]
    assert expected == pytest.approx(60.0, abs=0.5)
    assert slant[centre] == pytest.approx(expected, abs=0.02)


def test_walls_and_roofs_differ_in_shade():
    city = box_city([WALL])
    buildings, ground = split_ground(city.mesh)
    assert len(buildings.faces) + len(ground.faces) == len(city.mesh.faces)
    lit = sun_shaded(buildings, Sun())
    colours = np.asarray(lit.visual.vertex_colors)[lit.faces[:, 0], :3].astype(float)
    normals = lit.face_normals
    roof = colours[normals[:, 2] > 0.9].mean(axis=0)
    walls = [colours[normals @ n > 0.9].mean(axis=0) for n in ((1, 0, 0), (-1, 0, 0),
                                                                (0, -1, 0))]
    shades = [roof.sum()] + [w.sum() for w in walls]  # roof, east, west, south
    assert min(abs(a - b) for i, a in enumerate(shades) for b in shades[i + 1:]) > 10


@pytest.fixture(scope="module")
def pixel_world():
    return World(box_city([WALL, NORTH_EAST, TOWER]), detect_rule="pixels")


@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_point_rule_detects_at_the_centre_what_a_cell_test_sees(world, method):
    pose = np.array([0.0, 0.0, 10.0, 0.0, -10.0])
    world.set_targets([[70.0, 0.0, 4.0], [20.0, -6.0, 4.0]])  # 0 behind the wall
    try:
        seen = world.visible_points(pose, world.targets_m, max_range_m=world.detection_range_m,
                                    method=method)
        assert seen.tolist() == [False, True]
        detections = world.detect(pose, np.random.default_rng(0), detect_prob=1.0)
        assert [d.target_index for d in detections] == [1]
        np.testing.assert_array_equal(detections[0].position_m, [20.0, -6.0, 4.0])
        assert world.detect(pose, np.random.default_rng(0), detect_prob=0.0) == []
    finally:
        world.set_targets(np.zeros((0, 3)))


def test_sprite_points_cover_the_8_px_square_at_the_points_depth(world):
    pose = np.array([0.0, 0.0, 10.0, 20.0, -10.0])
    points = np.array([[50.0, 30.0, 4.0], [30.0, -5.0, 2.0]])
    u, v, z = project_points(points, pose, world.intrinsics)
    fragments = sprite_points(points, pose, world.intrinsics, 8)
    assert fragments.shape == (2, 64, 3)
    fu, fv, fz = project_points(fragments, pose, world.intrinsics)
    np.testing.assert_allclose(fz, np.repeat(z[:, None], 64, axis=1))
    for i in range(2):  # 8 x 8 distinct pixel centres, each within 4 px of the point
        columns, rows = np.unique(np.round(fu[i] - 0.5)), np.unique(np.round(fv[i] - 0.5))
        assert len(columns) == len(rows) == 8
        np.testing.assert_allclose(fu[i] % 1.0, 0.5, atol=1e-6)
        assert np.all(np.abs(fu[i] - u[i]) <= 4.0) and np.all(np.abs(fv[i] - v[i]) <= 4.0)


def test_sprite_rule_detects_a_target_just_below_a_roof_line():
    """The reference draws a target as an 8 px point sprite: a corner of it clears the
    wall's roof line when the centre is hidden by under 4 px (1.8 m at 72 m), so the
    sprite rule detects it and the point rule does not; deeper behind, neither does."""
    city = box_city([WALL])
    pose = np.array([0.0, 0.0, 30.0, 0.0, -10.0])
    # The line of sight over the wall's far roof edge (60, 0, 20) passes x = 70 at 18.3 m.
    targets = [[70.0, 0.0, 19.0], [70.0, 0.0, 17.5], [70.0, 0.0, 10.0]]
    found = {}
    for rule in ("point", "sprite"):
        world = World(city, detect_rule=rule)
        world.set_targets(targets)
        detections = world.detect(pose, np.random.default_rng(0), detect_prob=1.0)
        found[rule] = [d.target_index for d in detections]
        for d in detections:  # at the target's centre, as the point rule's
            np.testing.assert_array_equal(d.position_m, targets[d.target_index])
    assert found == {"point": [0], "sprite": [0, 1]}


def test_sprite_rule_sees_what_the_point_rule_sees_and_more():
    city = box_city([WALL, NORTH_EAST, TOWER])
    point, sprite = World(city, detect_rule="point"), World(city, detect_rule="sprite")
    rng = np.random.default_rng(3)
    targets = np.c_[rng.uniform(-150, 150, (300, 2)), np.full(300, 4.0)]
    targets = targets[~city.inside_building(targets)]
    counts = np.zeros(2, dtype=int)
    for pose in ([0.0, 0.0, 30.0, 0.0, -20.0], [-120.0, 80.0, 15.0, -30.0, -10.0],
                 [100.0, -100.0, 40.0, 135.0, -30.0]):
        sprite.set_targets(targets)
        centre = point.visible_points(np.array(pose), targets,
                                      max_range_m=point.detection_range_m)
        halo = sprite.sprite_visible(np.array(pose))
        assert not (centre & ~halo).any()
        counts += centre.sum(), halo.sum()
    assert counts[1] > counts[0]


def test_sprite_cells_are_the_seen_cells_and_their_halo():
    """The cells where a target's sprite is detectable: every cell whose centre is seen,
    and more; none inside a building."""
    city = box_city([WALL, NORTH_EAST, TOWER])
    world = World(city, detect_rule="sprite")
    poses = np.array([[0.0, 0.0, 30.0, 0.0, -20.0], [-120.0, 80.0, 15.0, -30.0, -10.0]])
    seen = world.visible_cells(poses.reshape(2, 1, 5), world.intrinsics,
                               max_range_m=world.detection_range_m)[:, 0]
    halo = world.sprite_cells(poses)
    assert halo.shape == seen.shape == (2, city.grid.n_cells)
    assert not (seen & ~halo).any() and halo.sum() > seen.sum()
    assert not halo[:, city.grid.inside_building].any()
    np.testing.assert_array_equal(halo[1], world.sprite_cells(poses[1]))


def test_sprite_cells_kernel_is_the_view_by_view_sprite_test():
    """The one-call kernel finds the cells :meth:`World.sprite_points_visible` finds one
    view at a time, and a yaw turn's cells are the union of its headings'."""
    city = box_city([WALL, NORTH_EAST, TOWER])
    world = World(city, detect_rule="sprite")
    poses = np.array([[0.0, 0.0, 30.0, 0.0, -20.0], [-120.0, 80.0, 15.0, -30.0, -10.0],
                      [90.0, 60.0, 45.0, 200.0, -35.0]])
    free = ~city.grid.inside_building
    by_view = np.zeros((len(poses), city.grid.n_cells), dtype=bool)
    for i, pose in enumerate(poses):
        by_view[i, free] = world.sprite_points_visible(pose, world.cell_points_m[free])
    np.testing.assert_array_equal(world.sprite_cells(poses), by_view)
    turn = world.sprite_cells(poses, n_yaws=4)
    headings = world.sprite_cells(yaw_turn(poses, 4))
    np.testing.assert_array_equal(turn, headings.any(axis=1))
    assert turn.sum() > by_view.sum()


def test_target_behind_building_hidden_in_open_detected(pixel_world):
    # From (0, 0, 10) looking east and a little down: target 0 behind the wall, target 1
    # in the open in front of it.
    world = pixel_world
    pose = np.array([0.0, 0.0, 10.0, 0.0, -10.0])
    world.set_targets([[70.0, 0.0, 4.0], [20.0, -6.0, 4.0]])
    try:
        detections = world.detect(pose, np.random.default_rng(0), detect_prob=1.0)
        assert [d.target_index for d in detections] == [1]
        det = detections[0]
        assert det.pixels > 100
        # The mean of the visible surface: within half a box of the true centre.
        assert np.linalg.norm(det.position_m - [20.0, -6.0, 4.0]) < 4.5
        assert det.position_m[0] == pytest.approx(16.0, abs=1.0)  # front face at x = 16
        rgb, _ = world.render(pose)
        u, v, _ = project_points(np.array([16.0, -6.0, 4.0]), pose, world.intrinsics)
        pixel = rgb[int(v), int(u)].astype(float)
        colour = TARGET_COLOURS[1].astype(float)
        cos = pixel @ colour / np.linalg.norm(pixel) / np.linalg.norm(colour)
        assert cos > 0.98  # the target's own (shaded) colour
        assert world.detect(pose, np.random.default_rng(0), detect_prob=0.0) == []
    finally:
        world.set_targets(np.zeros((0, 3)))


@pytest.mark.slow
def test_detection_rate_is_binomial():
    small = World(box_city([WALL]), Intrinsics(64, 64), detect_rule="pixels")
    small.set_targets([[20.0, 0.0, 4.0]])
    pose = np.array([0.0, 0.0, 10.0, 0.0, -10.0])
    rng = np.random.default_rng(72)
    trials = 400
    hits = sum(len(small.detect(pose, rng, detect_prob=0.95)) for _ in range(trials))
    sigma = np.sqrt(trials * 0.95 * 0.05)
    assert abs(hits - 0.95 * trials) < 4 * sigma
    # min_pixels is a real threshold: the target covers a known number of pixels.
    pixels = small.detect(pose, rng, detect_prob=1.0)[0].pixels
    assert small.detect(pose, rng, detect_prob=1.0, min_pixels=pixels + 1) == []


@pytest.mark.parametrize("distance_m, point, pixels", [(500.0, True, True), (900.0, True, False),
                                                       (1100.0, False, False)])
def test_point_rule_detects_an_unoccluded_target_to_1000_m(distance_m, point, pixels):
    """The reference's game: a target is a screen-space point, detectable to 1000 m;
    the physical rule (4 px of the 8 m box) stops at 640 m. Behind the wall: neither."""
    city = box_city([(1050.0, -600.0, 1060.0, -400.0, 200.0)], extent_m=1200.0, cells=60)
    pose = np.array([0.0, 0.0, 20.0, 0.0, -1.0])
    found = {}
    for rule in ("point", "pixels"):
        world = World(city, detect_rule=rule)
        assert world.seen_range_m == world.detection_range_m
        world.set_targets([[distance_m, 0.0, 4.0], [1100.0, -500.0, 4.0]])  # 1: behind wall
        found[rule] = [d.target_index for d in world.detect(pose, np.random.default_rng(0), 1.0)]
    assert found == {"point": [0] if point else [], "pixels": [0] if pixels else []}


@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_visible_cells_from_above_and_behind_a_wall(world, method):
    above = world.visible_cells(np.array([0.0, 0.0, 110.0, 0.0, -90.0]), method=method)
    # facing the wall
    behind = world.visible_cells(np.array([62.0, 0.0, 5.0, 180.0, 0.0]), method=method)
    assert above.sum() > 300
    assert behind.sum() < 10
    # Cells under a building are never visible.
    assert not above[world.city.grid.inside_building].any()


@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_visible_cells_batches_and_yaw_turn(world, method):
    poses = np.array([[0.0, 0.0, 30.0, 0.0, -30.0], [0.0, -50.0, 60.0, 45.0, -45.0],
                      [-100.0, 0.0, 20.0, 90.0, -20.0]])
    one_by_one = np.stack([world.visible_cells(p, method=method) for p in poses])
    batched = world.visible_cells(poses.reshape(3, 1, 5), method=method)
    assert batched.shape == (3, 1, world.city.grid.n_cells)
    np.testing.assert_array_equal(batched[:, 0], one_by_one)
    turn = world.visible_cells_turn(poses, n_yaws=4, method=method)
    assert turn.shape == (3, world.city.grid.n_cells)
    assert np.all(turn >= one_by_one)  # the turn includes the first heading
    assert np.all(turn.sum(axis=1) > 1.5 * one_by_one.sum(axis=1))


def _agreement(world, poses, n_sample, rng, method):
    buildings, _ = split_ground(world.city.mesh)
    ray = RayVisibility(buildings)
    k = world.visibility_intrinsics
    fast = world.visible_cells(poses, method=method)
    agree, count, seen = 0, 0, 0
    for pose, vis in zip(poses, fast, strict=True):
        idx = np.flatnonzero(in_view(world.cell_points_m, pose, k)[0])
        idx = rng.choice(idx, min(n_sample, len(idx)), replace=False)
        ref = ray.visible(pose, k, world.cell_points_m[idx])[0]
        agree += int((ref == vis[idx]).sum())
        count += len(idx)
        seen += int(ref.sum())
    return agree / count, seen


@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_visible_cells_agree_with_ray_casts_box_city(world, method):
    poses = np.array([[0.0, 0.0, 30.0, 0.0, -30.0], [0.0, -150.0, 60.0, 60.0, -35.0],
                      [-150.0, 150.0, 15.0, -30.0, -10.0], [100.0, 100.0, 80.0, -135.0, -50.0]])
    agreement, seen = _agreement(world, poses, 10_000, np.random.default_rng(0), method)
    assert seen > 200  # enough visible cells in the sample to mean something
    assert agreement > 0.98  # over in-view cells only (out-of-view ones agree trivially)


def _bundled_city():
    if importlib.util.find_spec("activescout.maps.pipeline") is None:
        pytest.skip("bundled maps need activescout.maps.pipeline (not landed yet)")
    from activescout.maps import load_city

    return load_city("philly_cc")


@pytest.fixture(scope="module")
def philly():
    return World(_bundled_city())


def test_renders_do_not_depend_on_pyrenders_node_order(philly, monkeypatch):
    # pyrender draws nodes at equal distance from the camera in set order, which follows
    # object ids: a process could draw the ground before the buildings or after, and the
    # pixels where a wall meets the ground (equal depth) took either colour (1-4 per
    # image on these views). Drawing the nodes in reverse must give the same images.
    from pyrender.renderer import Renderer

    poses = np.array([[x, y, 150.0, yaw, -45.0] for x, y, yaw in
                      ((0.0, 0.0, 0.0), (0.0, 0.0, 120.0), (-200.0, 100.0, 240.0),
                       (150.0, -100.0, 300.0))])
    before = [philly.render(p) for p in poses]
    ordered = Renderer._sorted_mesh_nodes
    monkeypatch.setattr(Renderer, "_sorted_mesh_nodes",
                        lambda self, scene: ordered(self, scene)[::-1])
    for pose, (rgb, depth_m) in zip(poses, before, strict=True):
        rgb_reversed, depth_reversed = philly.render(pose)
        assert np.array_equal(rgb_reversed, rgb)
        assert np.array_equal(depth_reversed, depth_m)


@pytest.mark.slow
@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_bundled_city_visible_from_above_and_street(philly, method):
    city = philly.city
    above = philly.visible_cells(np.array([300.0, 200.0, 150.0, 0.0, -90.0]), method=method)
    assert above.sum() > 150
    pose = _facing_a_wall(philly)
    behind = philly.visible_cells(pose, method=method)
    assert behind.sum() < 0.1 * above.sum()
    # Cells under buildings taller than the targets' altitude are hidden, up to those
    # within half a (2.3 m) visibility pixel of a roof edge; cells on 3 m sheds are seen.
    tall = city.heights.top_at(city.grid.centres_m) > city.scene.target_altitude_m + 1.0
    assert (above & tall).sum() <= 0.03 * above.sum()


def _facing_a_wall(world):
    """A street-level pose 3 m in front of a tall building's wall, looking at it."""
    tall = sorted(world.city.buildings, key=lambda b: -b.height_m)
    for building in tall[:40]:
        centre = np.array(building.footprint.centroid.coords[0])
        for yaw in range(0, 360, 45):
            d = np.array([np.cos(np.deg2rad(yaw)), np.sin(np.deg2rad(yaw))])
            crossing = LineString([centre, centre + 2000 * d]).intersection(
                building.footprint.exterior)
            points = [np.asarray(g.coords[0]) for g in getattr(crossing, "geoms", [crossing])
                      if not g.is_empty and g.geom_type == "Point"]
            if not points:
                continue
            xy = max(points, key=lambda q: np.linalg.norm(q - centre)) + 3.0 * d
            pose = np.array([*xy, 5.0, yaw + 180.0, 0.0])
            clear = building.footprint.exterior.distance(Point(xy)) > 2.5
            if clear and world.is_free(pose[:3]):
                return pose
    pytest.skip("no tall building with a free street in front of it")


@pytest.mark.slow
@pytest.mark.parametrize("method", VISIBILITY_METHODS)
def test_bundled_city_agrees_with_ray_casts(philly, method):
    rng = np.random.default_rng(6)
    poses = []
    while len(poses) < 6:
        p = np.array([rng.uniform(-700, 700), rng.uniform(-400, 400), rng.uniform(60, 150),
                      rng.uniform(-180, 180), rng.uniform(-85, -40)])
        if philly.is_free(p[:3]):
            poses.append(p)
    agreement, seen = _agreement(philly, np.array(poses), 50, rng, method)
    assert seen > 50  # of 300 sampled in-view cells
    assert agreement > 0.98


def test_bad_inputs(world):
    bad_poses = {
        "NaN": [np.nan, 0, 10, 0, 0],
        "below ground": [0, 0, -1, 0, 0],
        "inside a building": [50, 0, 10, 0, 0],
    }
    for why, pose in bad_poses.items():
        with pytest.raises(InvalidPoseError) as info:
            world.render(np.array(pose, dtype=float))
        assert isinstance(info.value, ValueError) and isinstance(info.value, UserError), why
    with pytest.raises(InvalidPoseError, match="inside a building"):
        world.visible_cells(np.array([[0, 0, 10, 0, 0], [50, 0, 10, 0, 0]], dtype=float))
    with pytest.raises(ValueError, match="5 numbers"):
        world.render(np.zeros(4))
    for size in [(0, 10), (10, -1)]:
        with pytest.raises(ValueError, match="image size"):
            Intrinsics(*size)
    for fov in (0.0, 180.0, -5.0):
        with pytest.raises(ValueError, match="FOV"):
            Intrinsics(64, 64, fov)
    with pytest.raises(ValueError, match="image size"):
        world.render_depth(np.array([0, 0, 10, 0, 0.0]), Intrinsics(5000, 10))
    with pytest.raises(ValueError, match="detect_prob"):
        world.detect(np.array([0, 0, 10, 0, 0.0]), np.random.default_rng(0), detect_prob=1.5)
    with pytest.raises(ValueError, match="NaN"):
        world.set_targets([[np.nan, 0, 0]])
    with pytest.raises(ValueError, match="n_yaws"):
        world.visible_cells_turn(np.array([0, 0, 10, 0, 0.0]), n_yaws=0)


def test_render_cli_writes_rgb_and_depth(tmp_path, monkeypatch):
    from PIL import Image
    from typer.testing import CliRunner

    from activescout.cli.main import app
    from activescout.maps import save_city

    save_city(box_city([WALL, TOWER], name="clibox"), tmp_path / "maps" / "clibox")
    monkeypatch.setenv("ACTIVESCOUT_MAPS_DIR", str(tmp_path / "maps"))
    out = tmp_path / "view.png"
    runner = CliRunner()
    result = runner.invoke(app, ["render", "--map", "clibox", "--pose=0,0,10,0,-10",
                                 "--out", str(out), "--targets", "3", "--seed", "1",
                                 "--width", "96", "--height", "64"])
    assert result.exit_code == 0, result.output
    rgb = np.asarray(Image.open(out))
    depth = np.asarray(Image.open(tmp_path / "view_depth.png"))
    assert rgb.shape == depth.shape == (64, 96, 3)
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 10  # a picture, not a blank
    for args, message in [(["--pose", "1,2,3"], "five numbers"),
                          (["--pose=50,0,10,0,0"], "inside a building"),
                          (["--pose=0,0,10,0,0", "--fov", "180"], "FOV"),
                          (["--pose=0,0,10,0,0", "--width", "0"], "image size")]:
        result = runner.invoke(app, ["render", "--map", "clibox", "--out", str(out), *args])
        assert isinstance(result.exception, UserError), args
        assert message in str(result.exception)


def _python(code: str, **env: str):
    import os
    import subprocess
    import sys

    environment = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    environment.update(env)
    return subprocess.run([sys.executable, "-c", code], env=environment, capture_output=True,
                          text=True, timeout=120)


@pytest.mark.slow
def test_headless_platform_is_chosen_before_pyrender():
    done = _python("import activescout.sim.headless as h, os; "
                   "print(h.PLATFORM, os.environ['PYOPENGL_PLATFORM'])")
    assert done.returncode == 0, done.stderr
    platform, env_value = done.stdout.split()
    assert platform == env_value and platform in ("egl", "osmesa")


def test_missing_headless_library_names_the_debian_package():
    import ctypes.util

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("OSMesa is installed here, so it cannot be missing")
    done = _python("from activescout.sim import World", PYOPENGL_PLATFORM="osmesa")
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert "HeadlessGLError" in last and "apt-get install libosmesa6" in last
