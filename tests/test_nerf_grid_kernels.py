"""The occupancy grid's CPU kernels (nerf/grid_kernels.py) against the torch path they
replace: the same seen and surface cells, the same intervals, the same renders."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from activescout.camera import Intrinsics, world_rays
from activescout.maps.synthetic import box_city
from activescout.nerf import NerfEnsemble, city_scene_box, get_profile, grid_kernels
from activescout.nerf.sampler import occupied_intervals, ray_box

BOXES = [(-30.0, -20.0, 0.0, 20.0, 40.0), (20.0, -40.0, 50.0, -10.0, 25.0),
         (10.0, 20.0, 40.0, 50.0, 60.0)]


@pytest.fixture(scope="module")
def scene():
    from activescout.sim import World

    city = box_city(BOXES, extent_m=100.0, cells=20, altitude_cap_m=80.0)
    world = World(city, Intrinsics(64, 64))
    poses = [np.array([-75.0, y, 60.0, yaw, -35.0]) for y, yaw in
             [(-60, 40), (-30, 20), (0, 0), (30, -20), (60, -40)]]
    poses.append(np.array([0.0, 0.0, 75.0, 90.0, -80.0]))  # straight down: few sky rays
    return city, poses, [world.render(p) for p in poses]


def _ensemble(scene, profile: str, kernels_on: bool, monkeypatch) -> NerfEnsemble:
    city, poses, images = scene
    monkeypatch.setattr(grid_kernels, "enabled", kernels_on)
    cfg = get_profile(profile)
    # a 4 x 4 lattice of marching rays per 64 px image side: many unmarked cells between
    cfg = dataclasses.replace(cfg, sampler=dataclasses.replace(cfg.sampler, occ_mark_rays_px=16))
    nerf = NerfEnsemble(city_scene_box(city), cfg, seed=5, map_name="boxes")
    for (rgb, depth), pose in zip(images, poses, strict=True):
        nerf.observe(rgb, depth, pose)
    return nerf


@pytest.mark.parametrize("profile", ["tiny", "cpu-fast"])
def test_marking_kernels_mark_the_cells_the_torch_path_marks(scene, monkeypatch, profile):
    torch_path = _ensemble(scene, profile, False, monkeypatch)
    kernel_path = _ensemble(scene, profile, True, monkeypatch)
    for mask in ("seen", "surface"):
        ref, ours = getattr(torch_path.occupancy, mask), getattr(kernel_path.occupancy, mask)
        assert 0 < int(ref.sum()) < len(ref)  # something, not everything, was marked
        assert torch.equal(ref, ours), mask
    assert int(torch_path.occupancy.surface.sum()) < int(torch_path.occupancy.seen.sum())


def _rays(nerf: NerfEnsemble, poses, px: int) -> tuple[torch.Tensor, ...]:
    intr = Intrinsics(px, px)
    rays = [world_rays(p, intr) for p in poses]
    o = torch.tensor(np.concatenate([r[0].reshape(-1, 3) for r in rays]), dtype=torch.float32)
    d = torch.tensor(np.concatenate([r[1].reshape(-1, 3) for r in rays]), dtype=torch.float32)
    near, far = ray_box(o, d, nerf.occupancy.lo, nerf.occupancy.hi)
    return o, d, torch.maximum(near, nerf.cfg.sampler.near_m / d.norm(dim=-1)), far


@pytest.mark.parametrize("keep", [24, 3])  # 3: most rays fill both lists and resume
def test_occupancy_march_kernel_gives_the_torch_intervals(scene, monkeypatch, keep):
    _, poses, _ = scene
    nerf = _ensemble(scene, "cpu-fast", True, monkeypatch)
    sampler = dataclasses.replace(nerf.cfg.sampler, coarse_keep=keep, fine_keep=keep)
    # the views, and views from the unseen west (through unknown, i.e. occupied, space)
    far_poses = [np.array([-95.0, y, 30.0, 0.0, -10.0]) for y in (-50.0, 0.0, 50.0)]
    o, d, near, far = _rays(nerf, list(poses) + far_poses, 24)
    out = {}
    for on in (False, True):
        monkeypatch.setattr(grid_kernels, "enabled", on)
        out[on] = occupied_intervals(o, d, near, far, nerf.occupancy, sampler)
    for name, ref, ours in zip(("t_lo", "t_hi", "valid", "resume"), out[False], out[True],
                               strict=True):
        assert torch.equal(ref, ours), name
    valid, resume = out[True][2], out[True][3]
    assert valid.any(1).float().mean() > 0.3  # many rays hold occupied pieces
    if keep == 3:  # the lists fill up: the rays resume where they stopped
        assert float((resume < far).float().mean()) > 0.3


@pytest.mark.slow  # end to end (training, renders, PSNR); the fast loop keeps the kernels' tests
def test_renders_and_psnr_are_the_torch_paths(scene, monkeypatch):
    _, poses, _ = scene
    nerf = _ensemble(scene, "tiny", True, monkeypatch)
    nerf.train(20)
    out = {}
    for on in (False, True):
        monkeypatch.setattr(grid_kernels, "enabled", on)
        out[on] = (nerf.render_batch(np.stack(poses[:3]), Intrinsics(16, 16)),
                   nerf.psnr(4, pixels=64))
    for key, ref in out[False][0].items():
        np.testing.assert_array_equal(out[True][0][key], ref, err_msg=key)
    assert out[True][1] == out[False][1]
