"""The NeRF belief's visibility: line of sight over the column tops of its surface grid
(the height-field kernel) against the reference voxel march through the 3-D grid."""

import numpy as np
import pytest
import torch

from activescout.belief.factory import nerf_belief
from activescout.belief.nerf import NerfBelief
from activescout.camera import Intrinsics
from activescout.episode.config import EpisodeConfig
from activescout.maps.synthetic import box_city
from activescout.nerf import NerfEnsemble, city_scene_box, get_profile
from activescout.nerf.occupancy import OccupancyGrid

BOXES = [
    (-30.0, -20.0, 0.0, 20.0, 40.0),
    (20.0, -40.0, 50.0, -10.0, 25.0),
    (10.0, 20.0, 40.0, 50.0, 60.0),
]
SCORING = Intrinsics(12, 12)


@pytest.fixture(scope="module")
def city():
    return box_city(BOXES, extent_m=100.0, cells=20, altitude_cap_m=80.0)


def _views(rng, n):
    """Poses on a ring around the boxes, looking in and down."""
    angle = rng.uniform(0.0, 2 * np.pi, n)
    radius = rng.uniform(60.0, 90.0, n)
    yaw = np.rad2deg(angle) + 180.0 + rng.uniform(-30.0, 30.0, n)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                            rng.uniform(40.0, 75.0, n), yaw, np.full(n, -35.0)])


def _observed(city, n_images, image_px):
    """A NeRF that has seen ``n_images`` images of the boxes (visibility needs no
    training: it reads the surfaces the depth images mark) and 100 candidate poses."""
    from activescout.sim import World

    world = World(city, Intrinsics(image_px, image_px))
    nerf = NerfEnsemble(city_scene_box(city), get_profile("tiny"), seed=3, map_name="boxes")
    rng = np.random.default_rng(0)
    for pose in _views(rng, n_images):
        nerf.observe(*world.render(pose), pose)
    poses = np.column_stack([rng.uniform(-90, 90, 100), rng.uniform(-90, 90, 100),
                             rng.uniform(30, 80, 100), rng.uniform(-180, 180, 100),
                             np.full(100, -35.0)])
    return nerf, poses


@pytest.fixture(scope="module")
def observed(city):
    """12 images of 64 px: enough surface for the comparison with the voxel march."""
    return _observed(city, 12, 64)


@pytest.fixture(scope="module")
def glimpsed(city):
    """3 images of 32 px: some surfaces, for tests that need any."""
    return _observed(city, 3, 32)


def _belief(city, nerf, visibility):
    return NerfBelief(nerf, city.scene, city.grid, steps_per_phase=0,
                      scoring_intrinsics=SCORING, visibility=visibility)


def test_column_tops_are_the_top_of_each_columns_highest_marked_cell():
    grid = OccupancyGrid(np.array([0.0, 0.0, -2.0]), np.array([3.0, 2.0, 4.0]), 1.0, 2, 1.0,
                         0.9, torch.device("cpu"))  # 3 x 2 x 6 cells of 1 m
    marked = torch.zeros((6, 2, 3), dtype=torch.bool)  # (z, y, x)
    marked[0, 0, 0] = marked[3, 0, 0] = True  # x 0, y 0: two cells, the higher is z 1-2
    marked[5, 1, 2] = True  # x 2, y 1: the top layer, 3-4 m
    tops = grid.column_tops_m(marked.reshape(-1))
    np.testing.assert_allclose(tops, [[2.0, -2.0, -2.0], [-2.0, -2.0, 4.0]])  # rows along y


@pytest.mark.slow  # ~4 s; the fast loop keeps the unit test above and the kernel's dense march
def test_column_tops_agree_with_the_exact_voxel_march(city, observed):
    nerf, poses = observed
    columns, march = _belief(city, nerf, "heightfield"), _belief(city, nerf, "render")
    in_view = march._in_fov_turn(poses)
    ours = columns.visible_cells_turn(poses) > 0
    # the march from the exact positions (the belief's own snaps them to 20 m)
    exact = in_view & march.clear_lines(poses[:, :3], march.cell_points_m, in_view)
    assert 0.3 < exact[in_view].mean() < 0.7  # both outcomes are common
    assert not (ours & ~in_view).any()
    # all below a column's top is solid, so the columns never see what the march hides
    # and hide only the space under observed surfaces that no camera saw into
    assert (ours & ~exact).sum() <= 0.001 * in_view.sum()
    assert (ours == exact)[in_view].mean() >= 0.98  # 98.9 % on this scene
    snapped = march.visible_cells_turn(poses) > 0
    assert (ours == snapped)[in_view].mean() >= 0.95  # 96.1 %


def test_the_columns_follow_new_images(city, glimpsed):
    nerf, poses = glimpsed
    blind = NerfEnsemble(city_scene_box(city), get_profile("tiny"), seed=3, map_name="boxes")
    belief = _belief(city, blind, "heightfield")
    in_view = belief._in_fov_turn(poses[:5])
    np.testing.assert_array_equal(belief.visible_cells_turn(poses[:5]) > 0, in_view)
    grid = nerf.occupancy  # the other NeRF's surfaces, marked as new images would
    surface = grid.lo + (grid.cell_ijk(torch.nonzero(grid.surface).squeeze(1)) + 0.5) * grid.cell
    blind.occupancy.mark(torch.zeros(0, 3), surface)
    assert (belief.visible_cells_turn(poses[:5]) > 0).sum() < in_view.sum()


def test_the_episode_config_picks_the_nerf_beliefs_visibility(city):
    config = EpisodeConfig(policy="nerf-mi", nerf_profile="tiny", precision="fp32")
    assert nerf_belief(config, city).visibility == "heightfield"
    assert nerf_belief(config.override(visibility="render"), city).visibility == "render"
    with pytest.raises(ValueError, match="unknown visibility 'voxels'"):
        _belief(city, nerf_belief(config, city).nerf, "voxels")


def test_the_closed_surface_hides_what_the_truth_hides_and_no_street_beside_a_wall(
        city, observed):
    """Against the true map's line of sight from the same poses: the observed surface
    closed by one voxel (the default) agrees with it on more cells than the surface
    grown by one, which hides the cells beside every wall, and it sees almost nothing
    the truth hides."""
    from activescout.sim import World

    nerf, poses = observed
    poses = poses[city.is_free(poses[:, :3], clearance_m=0.0)]
    truth = World(city, SCORING).visible_cells_turn(poses, n_yaws=4, intrinsics=SCORING)
    rates = {}
    for occluders in ("closed", "dilated"):
        belief = NerfBelief(nerf, city.scene, city.grid, steps_per_phase=0,
                            scoring_intrinsics=SCORING, occluders=occluders)
        in_view = belief._in_fov_turn(poses)
        ours = belief.visible_cells_turn(poses) > 0
        rates[occluders] = ((ours == truth)[in_view].mean(), (ours & ~truth)[in_view].mean(),
                            (truth & ~ours)[in_view].mean())
    print({k: [round(float(x), 3) for x in v] for k, v in rates.items()})
    (agree_closed, false_closed, _), (agree_dilated, _, missed_dilated) = (
        rates["closed"], rates["dilated"])
    assert agree_closed > agree_dilated + 0.02
    assert false_closed < 0.02
    assert missed_dilated > 0.05


def test_the_known_ground_hides_nothing_and_keeps_every_building_voxel(city, observed):
    """``ground = "known"``: the ground layer of a column with nothing solid above it
    hides nothing; every column with more keeps all its voxels, so a cell standing under
    the ground voxel's top is seen from farther off and nothing standing is seen through."""
    from activescout.sim import World

    nerf, poses = observed
    observed_ground = NerfBelief(nerf, city.scene, city.grid, steps_per_phase=0,
                                 scoring_intrinsics=SCORING, cell_altitude_m=0.5)
    known = NerfBelief(nerf, city.scene, city.grid, steps_per_phase=0,
                       scoring_intrinsics=SCORING, cell_altitude_m=0.5, ground="known")
    grid = nerf.occupancy
    nx, ny, nz = (int(d) for d in grid.dims)
    before = observed_ground._occluding_grid().view(nz, ny, nx)
    after = known._occluding_grid().view(nz, ny, nx)
    layer = grid.ground_layer
    standing = before[layer + 1:].any(dim=0)  # columns with something above the ground
    bare = before[: layer + 1].any(dim=0) & ~standing
    assert bare.sum() > 100 and standing.sum() > 10  # the scene has both
    assert torch.equal(after[:, standing], before[:, standing])
    assert not after[:, bare].any() and torch.equal(after[layer + 1:], before[layer + 1:])
    # cells at 0.5 m stand under the ground voxel's top, at 2 m on this grid
    assert grid.ground_top_m > 0.5
    poses = poses[city.is_free(poses[:, :3], clearance_m=0.0)]
    truth = World(city, SCORING, cell_altitude_m=0.5).visible_cells_turn(
        poses, n_yaws=4, intrinsics=SCORING)
    in_view = known._in_fov_turn(poses)
    seen_observed = observed_ground.visible_cells_turn(poses) > 0
    seen_known = known.visible_cells_turn(poses) > 0
    assert not (seen_observed & ~seen_known).any()  # it only ever sees more
    assert (seen_known == truth)[in_view].mean() > (seen_observed == truth)[in_view].mean()
    assert (seen_known & ~truth)[in_view].mean() < 0.02
    with pytest.raises(ValueError, match="unknown ground 'flat'"):
        NerfBelief(nerf, city.scene, city.grid, steps_per_phase=0, scoring_intrinsics=SCORING,
                   ground="flat")
