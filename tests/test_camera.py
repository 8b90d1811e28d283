import numpy as np
import pytest

from activescout.camera import (
    Intrinsics,
    matrix_to_pose,
    pose_to_matrix,
    project_points,
    unproject_points,
    validate_pose,
    world_rays,
    yaw_turn,
)


def forward_of(pose):
    return -pose_to_matrix(np.array(pose, dtype=float))[:3, 2]


def test_yaw_zero_looks_east_yaw_ninety_north_pitch_down():
    np.testing.assert_allclose(forward_of([0, 0, 0, 0, 0]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(forward_of([0, 0, 0, 90, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(forward_of([0, 0, 0, 30, -90]), [0, 0, -1], atol=1e-12)


def test_matrix_is_a_rotation_with_camera_up_towards_sky():
    m = pose_to_matrix(np.array([1, 2, 3, 40, -30.0]))
    r = m[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert m[2, 1] > 0  # camera y (up) has a positive world z component


def test_pose_round_trip_batched_including_straight_down():
    rng = np.random.default_rng(0)
    poses = np.column_stack(
        [rng.uniform(-100, 100, (50, 3)), rng.uniform(-179, 179, 50), rng.uniform(-90, 89, 50)]
    )
    poses[:5, 4] = -90.0
    np.testing.assert_allclose(matrix_to_pose(pose_to_matrix(poses)), poses, atol=1e-9)


def test_projection_inverts_rays_at_depth():
    intr = Intrinsics(40, 30, 70.0)
    pose = np.array([5.0, -3.0, 20.0, 25.0, -35.0])
    origins, dirs = world_rays(pose, intr)
    points = origins + 12.5 * dirs
    u, v, z = project_points(points, pose, intr)
    np.testing.assert_allclose(z, 12.5, atol=1e-9)
    np.testing.assert_allclose(u, np.arange(40)[None, :] + 0.5 + 0 * u, atol=1e-9)
    np.testing.assert_allclose(v, np.arange(30)[:, None] + 0.5 + 0 * v, atol=1e-9)


def test_unproject_inverts_project_at_any_image_point():
    intr = Intrinsics(40, 30, 70.0)
    pose = np.array([5.0, -3.0, 20.0, 25.0, -35.0])
    rng = np.random.default_rng(0)
    u, v, z = rng.uniform(-5, 45, 50), rng.uniform(-5, 35, 50), rng.uniform(1, 300, 50)
    points = unproject_points(u, v, z, pose, intr)
    for want, got in zip((u, v, z), project_points(points, pose, intr), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    origins, dirs = world_rays(pose, intr)  # the pixel centres' rays, scaled to z-depth
    np.testing.assert_allclose(
        unproject_points(np.arange(40)[None, :] + 0.5, np.arange(30)[:, None] + 0.5, 12.5,
                         pose, intr), origins + 12.5 * dirs, atol=1e-9)


def test_intrinsics_focal_and_validation():
    assert Intrinsics(320, 320, 90.0).focal_px == pytest.approx(160.0)
    for bad in ((0, 10, 90.0), (10, -1, 90.0), (10, 10, 0.0), (10, 10, 180.0)):
        with pytest.raises(ValueError):
            Intrinsics(*bad)


def test_validate_pose_rejects_nan_and_bad_shape():
    with pytest.raises(ValueError, match="NaN"):
        validate_pose([0, 0, np.nan, 0, 0])
    with pytest.raises(ValueError, match="5 numbers"):
        validate_pose([0, 0, 0])


def test_yaw_turn_covers_full_circle():
    turn = yaw_turn(np.array([0, 0, 50, 170.0, -20]), n_yaws=4)
    assert turn.shape == (4, 5)
    assert sorted(np.round(turn[:, 3]) % 360) == [80, 170, 260, 350]
    assert np.all(turn[:, 4] == -20)
