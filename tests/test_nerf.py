"""NeRF ensemble on a small box city rendered by the simulator (64 x 64 images)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from activescout.belief.information import gaussian_mixture_information, occupancy_information
from activescout.camera import Intrinsics
from activescout.errors import UserError
from activescout.maps.synthetic import box_city
from activescout.nerf import (
    NerfEnsemble,
    NonFiniteLossError,
    city_scene_box,
    get_profile,
)

# box 0 is the one the cameras face; the scene's west (x < -80) is never looked at
BOXES = [(-30.0, -20.0, 0.0, 20.0, 40.0), (20.0, -40.0, 50.0, -10.0, 25.0),
         (10.0, 20.0, 40.0, 50.0, 60.0)]
TRAIN_STEPS = 200
PSNR_BAR_DB = 24.0


@pytest.fixture(scope="module")
def threads():
    # one thread: on a shared 2-core machine OpenMP threads that spin-wait for each other
    # are many times slower than one thread that does the work
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def scene(threads):
    from activescout.sim import World

    city = box_city(BOXES, extent_m=100.0, cells=20, altitude_cap_m=80.0)
    world = World(city, Intrinsics(64, 64))
    # cameras west of the boxes, all looking east-ish and down
    poses = [np.array([-75.0, y, 60.0, yaw, -35.0 + 4.0 * np.sin(i)])
             for i, (y, yaw) in enumerate([(-60, 40), (-30, 20), (0, 0), (30, -20), (60, -40),
                                           (-45, 10), (15, 5), (45, -10)])]
    poses += [np.array([-20.0, -80.0, 60.0, 45.0, -40.0]),
              np.array([-20.0, 80.0, 60.0, -45.0, -40.0])]
    images = [world.render(p) for p in poses]
    return city, world, poses, images


def _fit(scene, cfg) -> tuple[NerfEnsemble, dict]:
    """An ensemble of ``cfg`` trained on every image of the scene: 1 step, then
    TRAIN_STEPS more; PSNR on all images before and after."""
    city, _, poses, images = scene
    nerf = NerfEnsemble(city_scene_box(city), cfg, seed=3, map_name="boxes")
    for (rgb, depth), pose in zip(images, poses, strict=True):
        nerf.observe(rgb, depth, pose)
    psnr_before = nerf.psnr(len(images))
    first = nerf.train(1)
    last = nerf.train(TRAIN_STEPS)
    return nerf, {"psnr_before": psnr_before, "psnr_after": nerf.psnr(len(images)),
                  "loss_first": first["loss"], "loss_last": last["loss"], "stats": last}


@pytest.fixture(scope="module")
def trained(scene):
    return _fit(scene, get_profile("tiny"))


@pytest.mark.slow
def test_training_lowers_loss_and_lifts_psnr(trained):
    nerf, r = trained
    assert r["loss_last"] < 0.5 * r["loss_first"]
    assert r["psnr_before"] < 15.0
    assert r["psnr_after"] > PSNR_BAR_DB, r
    stats = r["stats"]
    assert stats["steps"] == TRAIN_STEPS and stats["samples_per_s"] > 0
    assert stats["rays_per_s"] * stats["seconds"] == pytest.approx(
        TRAIN_STEPS * nerf.cfg.trainer.rays_per_batch * nerf.members, rel=1e-6)


@pytest.mark.slow
def test_rendered_wall_depth_matches_ground_truth(scene, trained):
    _, world, _, _ = scene
    nerf, _ = trained
    pose = np.array([-75.0, 0.0, 20.0, 0.0, 0.0])  # faces the west wall of box 0 at x = -30
    _, true_depth = world.render(pose)
    out = nerf.render(pose)
    centre = (slice(24, 40), slice(24, 40))
    assert np.all(true_depth[centre] > 0)
    err = np.abs(out["depth_mean"][centre] - true_depth[centre])
    assert np.median(err) < 1.0 and err.mean() < 2.5, (np.median(err), err.mean())
    assert out["depth"].shape == (2, 64, 64) and out["rgb"].shape == (2, 64, 64, 3)


@pytest.mark.slow
def test_density_high_inside_box_low_in_open_air(trained):
    nerf, _ = trained
    # the shell of box 0: from 0.5 m outside to 1.5 m inside its roof and west wall (deeper
    # inside no ray ever reached: the field is unconstrained there, rendering never needs it)
    depth_in = np.linspace(-0.5, 1.5, 8)
    roof = np.stack([np.full(8, -15.0), np.zeros(8), 40.0 - depth_in], axis=-1)
    wall = np.stack([-30.0 + depth_in, np.full(8, 5.0), np.full(8, 20.0)], axis=-1)
    air = np.array([[-50.0, 0.0, 50.0], [-60.0, -20.0, 40.0], [-40.0, 30.0, 55.0]])
    assert nerf.density(roof).shape == (2, 8)
    # the west wall faces every camera: dense in each member. The roof is seen at ~18 deg
    # from above its plane only, and one member may leave it thin (over seeds 3-6 a
    # member's peak was 0.3-403 /m, whichever the rounding of its sums): dense in the
    # ensemble's densest member, as the occupancy grid reads it
    assert np.all(nerf.density(wall).max(1) > 5.0), nerf.density(wall)
    assert nerf.density(roof, reduce="max").max() > 5.0, nerf.density(roof)
    assert np.all(nerf.density(air) < 0.05), nerf.density(air)
    assert nerf.density(torch.as_tensor(air), reduce="mean").shape == (3,)


UNSEEN_VIEW = np.array([-70.0, 0.0, 40.0, 180.0, -30.0])  # looks west, where no camera did


@pytest.mark.slow
def test_variances_small_on_trained_surface_large_in_unseen_space(scene, trained):
    nerf, _ = trained
    _, _, poses, _ = scene
    seen = nerf.render(poses[2])
    unseen = nerf.render(UNSEEN_VIEW)
    surface = seen["depth_mean"] > 0
    assert np.median(seen["depth_var"][:, surface]) < 1.0  # m^2, at 60-150 m range
    assert np.median(seen["rgb_var"][:, surface]) < 1e-3
    assert np.mean(unseen["depth_mix_var"]) > 10 * np.median(seen["depth_mix_var"][surface])
    assert np.mean(unseen["rgb_mix_var"]) > 2 * np.mean(seen["rgb_mix_var"])
    i_seen = gaussian_mixture_information(seen["rgb"][:, None], seen["rgb_var"][:, None], 1e-4)
    i_unseen = gaussian_mixture_information(unseen["rgb"][:, None], unseen["rgb_var"][:, None],
                                            1e-4)
    assert i_unseen > i_seen
    assert (occupancy_information(unseen["opacity"][:, None])
            > occupancy_information(seen["opacity"][:, None]))


@pytest.mark.slow
def test_members_differ_where_data_is_thin(scene, trained):
    nerf, _ = trained
    _, _, poses, _ = scene
    seen = nerf.render(poses[2])
    unseen = nerf.render(UNSEEN_VIEW)
    def gap(out, key):
        return np.abs(out[key][0] - out[key][1]).mean()

    assert gap(unseen, "opacity") > 2 * gap(seen, "opacity")
    assert gap(unseen, "rgb") > gap(seen, "rgb")
    # each member saw its own bootstrap resample of the images
    w = nerf.buffer.weights[:, : nerf.n_images]
    assert not torch.equal(w[0], w[1])


@pytest.mark.slow
def test_transmittance_through_box_and_open_air(trained):
    nerf, _ = trained
    origins = np.array([[-70.0, 0.0, 20.0], [-70.0, 0.0, 55.0], [-70.0, -10.0, 50.0]])
    targets = np.array([[5.0, 0.0, 20.0], [-35.0, 0.0, 50.0], [-40.0, 30.0, 45.0]])
    t = nerf.transmittance(origins, targets)
    assert t.shape == (2, 3)
    assert np.all(t[:, 0] < 0.05), t
    assert np.all(t[:, 1:] > 0.9), t


@pytest.mark.slow
def test_checkpoint_round_trip_and_refuses_other_map(trained, scene, tmp_path):
    nerf, _ = trained
    _, _, poses, _ = scene
    path = nerf.save(tmp_path / "nerf.pt", images=True)
    back = NerfEnsemble.load(path, map_name="boxes")
    a, b = nerf.render(poses[0]), back.render(poses[0])
    np.testing.assert_allclose(a["rgb"], b["rgb"], atol=1e-6)
    np.testing.assert_allclose(a["depth"], b["depth"], atol=1e-4)
    assert back.n_images == nerf.n_images
    back.train(2)  # carries on training from the restored optimiser and buffer
    with pytest.raises(UserError, match="map 'boxes'"):
        NerfEnsemble.load(path, map_name="philly_cc")
    with pytest.raises(UserError, match="does not exist"):
        NerfEnsemble.load(tmp_path / "none.pt", map_name="boxes")


def _small(city, lazy_tables: bool = False) -> NerfEnsemble:
    cfg = get_profile("tiny")
    cfg = dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, rays_per_batch=64,
                                                               lazy_tables=lazy_tables))
    return NerfEnsemble(city_scene_box(city), cfg, seed=0, map_name="boxes")


def test_bad_inputs(scene):
    city, _, poses, images = scene
    nerf = _small(city)
    rgb, depth = images[0]
    with pytest.raises(UserError, match="no images"):
        nerf.train(5)
    with pytest.raises(UserError, match="outside the NeRF's scene box"):
        nerf.observe(rgb, depth, np.array([0.0, 0.0, 500.0, 0.0, -45.0]))
    bad = depth.copy()
    bad[3, 3] = np.nan
    with pytest.raises(UserError, match="NaN"):
        nerf.observe(rgb, bad, poses[0])
    with pytest.raises(UserError, match="NaN"):
        nerf.observe(np.full((64, 64, 3), np.nan), depth, poses[0])
    with pytest.raises(UserError, match="shape"):
        nerf.observe(rgb, depth[:10], poses[0])
    with pytest.raises(UserError, match="5 numbers"):
        nerf.observe(rgb, depth, np.zeros(3))
    with pytest.raises(UserError, match="scene box is empty"):
        NerfEnsemble((np.zeros(3), np.zeros(3)))
    with pytest.raises(UserError, match="unknown NeRF profile"):
        get_profile("gpu-turbo")
    nerf.observe(rgb, depth, poses[0])
    with pytest.raises(UserError, match="outside"):
        nerf.render(np.array([1e4, 0.0, 10.0, 0.0, 0.0]))


def _trained_on_one_image(scene) -> NerfEnsemble:
    city, _, poses, images = scene
    nerf = _small(city)
    nerf.observe(*images[0], poses[0])
    nerf.train(2)
    return nerf


def _assert_step_refused(nerf: NerfEnsemble, match: str) -> None:
    """The next training step raises NonFiniteLossError and leaves the model as it was."""
    before = {k: v.clone() for k, v in nerf.fields.state_dict().items()}
    with pytest.raises(NonFiniteLossError, match=match):
        nerf.train(1)
    after = nerf.fields.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_nan_loss_is_reported_and_model_unchanged(scene):
    nerf = _trained_on_one_image(scene)
    nerf.buffer.depth[0, :] = float("nan")  # corrupt the buffer behind the validation
    _assert_step_refused(nerf, "not applied")


def _one_nan(grad: torch.Tensor) -> torch.Tensor:
    """``grad`` with one value NaN."""
    return grad.flatten().index_fill(0, torch.tensor([7]), float("nan")).view_as(grad)


def _poison_table_gradients(encoding):
    """One NaN in the gradient that reaches an encoding's tables (their RowGrads): a hook
    on its features. Returns the handle that removes it."""
    def poison(module, args, features):
        if features.requires_grad:  # not the density queries of the occupancy refresh
            features.register_hook(_one_nan)
    return encoding.register_forward_hook(poison)


def test_nan_gradient_with_finite_loss_is_reported_and_model_unchanged(scene):
    nerf = _trained_on_one_image(scene)
    # one NaN in one member's table gradient, the loss itself finite
    hook = _poison_table_gradients(nerf.fields[1].encoding)
    _assert_step_refused(nerf, "non-finite gradients")
    hook.remove()
    nerf.train(1)  # and training goes on once the gradients are finite again


@pytest.fixture
def two_threads():
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(1)


@pytest.mark.parametrize("lazy", [False, True], ids=["dense-adam", "lazy-adam"])
@pytest.mark.slow
def test_members_trained_on_two_threads_at_once_give_the_one_thread_model(scene, two_threads,
                                                                         lazy):
    """With two torch threads each member's pass (and, with lazy Adam, its table update)
    runs on its own thread; the model and its renders are bit for bit those of one
    thread, member after member."""
    city, _, poses, images = scene
    models = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        nerf = _small(city, lazy_tables=lazy)
        nerf.trainer.members.enabled = True
        for (rgb, depth), pose in zip(images[:4], poses[:4], strict=True):
            nerf.observe(rgb, depth, pose)
        nerf.train(12)
        models.append(nerf)
    one, two = models
    assert one.trainer.members._pool is None and two.trainer.members._pool is not None
    state_one, state_two = one.fields.state_dict(), two.fields.state_dict()
    assert all(torch.equal(state_one[k], state_two[k]) for k in state_one)
    assert torch.equal(one.occupancy.ema, two.occupancy.ema)
    torch.set_num_threads(1)
    view_one = one.render(poses[5], Intrinsics(16, 16))
    torch.set_num_threads(2)
    view_two = two.render(poses[5], Intrinsics(16, 16))
    assert all(np.array_equal(view_one[k], view_two[k]) for k in view_one)


@pytest.mark.parametrize("lazy", [False, True], ids=["dense-adam", "lazy-adam"])
@pytest.mark.slow
def test_the_torch_path_trains_as_the_cpu_kernels_do(scene, monkeypatch, lazy):
    """What other devices run (the encoding, RowGrads and lazy Adam as torch ops), here
    with the CPU kernels switched off: the same losses to rounding (features differ in
    the order of a sum, so not bit for bit), the same touched rows each step."""
    from activescout.nerf import kernels

    city, _, poses, images = scene
    losses = {}
    for enabled in (True, False):
        monkeypatch.setattr(kernels, "enabled", enabled)
        nerf = _small(city, lazy_tables=lazy)
        for (rgb, depth), pose in zip(images[:3], poses[:3], strict=True):
            nerf.observe(rgb, depth, pose)
        losses[enabled] = [nerf.train(1)["loss"] for _ in range(4)]
        assert not any(g.pending for g in nerf.fields[0].encoding.row_grads.values())
    np.testing.assert_allclose(losses[False], losses[True], rtol=1e-3)
    assert losses[True][-1] < losses[True][0]


@pytest.mark.slow
def test_a_nan_gradient_is_refused_on_two_threads_too(scene, two_threads):
    nerf = _trained_on_one_image(scene)
    nerf.trainer.members.enabled = True
    hook = _poison_table_gradients(nerf.fields[1].encoding)
    _assert_step_refused(nerf, "non-finite gradients")
    hook.remove()


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present")
def test_cuda_without_gpu_is_a_clear_error():
    with pytest.raises(UserError, match="no GPU"):
        NerfEnsemble((np.zeros(3), np.ones(3)), device="cuda")


@pytest.mark.slow
def test_render_batch_shapes(scene, trained):
    nerf, _ = trained
    _, _, poses, _ = scene
    out = nerf.render_batch(np.stack(poses[:3]), Intrinsics(8, 6))
    assert out["rgb"].shape == (3, 2, 6, 8, 3)
    assert out["depth_var"].shape == (3, 2, 6, 8)
    assert out["rgb_mean"].shape == (3, 6, 8, 3) and out["opacity_mean"].shape == (3, 6, 8)
    single = nerf.render(poses[1], Intrinsics(8, 6))
    np.testing.assert_allclose(single["depth"], out["depth"][1], atol=1e-3)


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present")
def test_cli_nerf_fit_refuses_cuda_without_gpu():
    from typer.testing import CliRunner

    from activescout.cli.main import app

    result = CliRunner().invoke(app, ["nerf-fit", "--device", "cuda", "--images", "1"])
    assert isinstance(result.exception, UserError) and "no GPU" in str(result.exception)


def test_plane_encoding_matches_plain_bilinear_interpolation():
    """The fused gather (embedding_bag forward, plane-major scatter-add backward) gives the
    values and table gradients of plain bilinear / linear interpolation via autograd."""
    from activescout.nerf.config import EncodingConfig
    from activescout.nerf.encoding import PlaneEncoding

    lo, hi = np.array([-50.0, -30.0, -2.0]), np.array([50.0, 30.0, 40.0])
    cfg = EncodingConfig(plane_levels=2, plane_coarsest_m=8.0, plane_finest_m=2.0,
                         side_plane_m=4.0, z_levels=2, z_coarsest_m=8.0, z_finest_m=1.0,
                         features=3, init_scale=1.0)
    enc = PlaneEncoding(lo, hi, cfg, torch.Generator().manual_seed(0))
    pts = torch.rand(500, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float32)
    pts = torch.as_tensor(lo, dtype=torch.float32) + pts * torch.as_tensor(hi - lo,
                                                                           dtype=torch.float32)
    out = enc(pts)
    weights = torch.randn(out.shape, generator=torch.Generator().manual_seed(2))
    (out * weights).sum().backward()

    plane = enc.plane_table.detach().clone().requires_grad_(True)
    line = enc.line_table.detach().clone().requires_grad_(True)
    p = enc.local(pts)
    feats = []
    for g in range(enc.n_planes):
        a, b = int(enc.axes_a[g]), int(enc.axes_b[g])
        na, nb = int(enc.n_a[g]), int(enc.n_b[g])
        ca, cb = p[:, a] * enc.scale_a[g], p[:, b] * enc.scale_b[g]
        ia, ib = ca.floor().clamp(0, na - 2), cb.floor().clamp(0, nb - 2)
        fa, fb = (ca - ia)[:, None], (cb - ib)[:, None]
        grid = plane[int(enc.offsets[g]):int(enc.offsets[g]) + na * nb].view(nb, na, -1)
        ia, ib = ia.long(), ib.long()
        feats.append((1 - fa) * (1 - fb) * grid[ib, ia] + fa * (1 - fb) * grid[ib, ia + 1]
                     + (1 - fa) * fb * grid[ib + 1, ia] + fa * fb * grid[ib + 1, ia + 1])
    for level in range(enc.n_lines):
        nz, off = int(enc.n_z[level]), int(enc.z_off[level])
        cz = p[:, 2] * enc.scale_z[level]
        iz = cz.floor().clamp(0, nz - 2)
        fz = (cz - iz)[:, None]
        iz = iz.long() + off
        feats.append((1 - fz) * line[iz] + fz * line[iz + 1])
    ref = torch.cat(feats, dim=1)
    (ref * weights).sum().backward()
    assert torch.allclose(out, ref, atol=1e-5)
    assert torch.allclose(enc.plane_table.grad, plane.grad, atol=1e-4)
    assert torch.allclose(enc.line_table.grad, line.grad, atol=1e-4)


def test_occupancy_density_refresh_reaches_cells_seen_after_the_last_refresh():
    from activescout.nerf.occupancy import OccupancyGrid

    grid = OccupancyGrid(np.zeros(3), np.full(3, 10.0), 1.0, 2, 0.01, 0.9,
                         torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    dense = lambda p: torch.ones(len(p))  # noqa: E731 - a field dense everywhere
    first = torch.tensor([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    grid.mark(first, torch.empty(0, 3))
    grid.update(dense, 1000, gen)
    later = torch.tensor([[8.5, 8.5, 8.5]])
    grid.mark(later, torch.empty(0, 3))
    grid.update(dense, 1000, gen)
    flat, _ = grid.cell_index(torch.cat([first, later]))
    assert torch.all(grid.ema[flat] > 0.5)
    assert int((grid.ema > 0).sum()) == 3  # only seen cells are refreshed


def test_occupancy_refresh_keeps_the_largest_of_a_cells_samples():
    """Cells are drawn with replacement: a cell drawn twice keeps its larger density,
    whatever order the writes land in (an indexed assignment kept the last write, which
    made runs depend on the thread count)."""
    from activescout.nerf.occupancy import OccupancyGrid

    grid = OccupancyGrid(np.zeros(3), np.full(3, 10.0), 1.0, 2, 0.01, 0.9,
                         torch.device("cpu"))
    grid.mark(torch.rand(200, 3, generator=torch.Generator().manual_seed(1)) * 10,
              torch.empty(0, 3))
    seen = torch.nonzero(grid.seen).squeeze(1)
    calls = []

    def jitter_density(points):  # the x jitter inside the cell, distinct per sample
        calls.append(points)
        return points[:, 0] - points[:, 0].floor()

    grid.update(jitter_density, len(seen) // 2, torch.Generator().manual_seed(0))
    flat, _ = grid.cell_index(calls[0])
    assert len(flat.unique()) < len(flat)  # some cell was drawn more than once
    expected = torch.zeros_like(grid.ema).scatter_reduce_(0, flat, jitter_density(calls[0]),
                                                          reduce="amax")
    assert torch.equal(grid.ema, expected)


@pytest.mark.slow
def test_lazy_table_adam_trains_to_the_same_bar(scene):
    """The tiny profile with the cpu profiles' optimiser (lazy Adam on the tables)."""
    cfg = get_profile("tiny")
    cfg = dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, lazy_tables=True))
    nerf, r = _fit(scene, cfg)
    assert type(nerf.trainer.optimizer).__name__ == "LazyAdam"
    assert r["loss_last"] < 0.5 * r["loss_first"]
    assert r["psnr_after"] > PSNR_BAR_DB
    assert all(get_profile(name).trainer.lazy_tables for name in ("cpu-fast", "cpu-fine"))
    assert not get_profile("paper").trainer.lazy_tables


def test_free_space_loss_pulls_log_density_down_above_half_the_threshold():
    from activescout.nerf.losses import free_space

    threshold = 0.01
    sigma = torch.tensor([0.0, 0.004, 0.02, 2.0], requires_grad=True)
    loss = free_space(sigma, threshold)
    loss.backward()
    expected = (np.log(0.02 / 0.005) + np.log(2.0 / 0.005)) / 4
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-5)
    # the same pull on log-density for a faint floater as for a dense one, none below
    # half the threshold, and a finite gradient where the field is empty
    log_grad = sigma.grad * sigma.detach()
    assert torch.all(torch.isfinite(sigma.grad))
    assert log_grad[:2].abs().max() == 0.0
    assert torch.allclose(log_grad[2:], torch.full((2,), 0.25))
    assert float(free_space(torch.zeros(0), threshold)) == 0.0


def test_occupancy_free_points_lie_in_seen_cells_clear_of_surfaces():
    from activescout.nerf.occupancy import OccupancyGrid

    grid = OccupancyGrid(np.zeros(3), np.full(3, 10.0), 1.0, 2, 0.01, 0.9,
                         torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    assert grid.free_points(16, gen).shape == (0, 3)  # nothing seen yet
    xs = torch.arange(10) + 0.5
    row = torch.stack([xs, torch.full_like(xs, 0.5), torch.full_like(xs, 0.5)], dim=-1)
    grid.mark(row, torch.tensor([[9.5, 0.5, 0.5]]))  # a row of seen cells, a surface at x=9
    grid.ema[grid.cell_index(torch.tensor([[2.5, 0.5, 0.5]]))[0]] = 1.0  # a floater at x=2
    points = grid.free_points(400, gen)
    assert points.shape == (400, 3)
    cells = points.floor()
    assert torch.all(cells[:, 1:] == 0) and torch.all(cells[:, 0] <= 7)  # x=8 is next to 9
    assert int((cells[:, 0] == 2).sum()) >= 200  # half from the floater


@pytest.mark.slow
def test_free_space_loss_clears_floaters_from_seen_space(scene):
    """Training rays cross free space in a few long strata, so the field keeps density
    there that the renderer (1 m pieces through every occupied cell) adds up; points drawn
    in seen free cells away from surfaces pull it below the occupancy threshold."""
    city, _, poses, images = scene
    floaters = {}
    for weight in (0.0, 0.3):
        cfg = get_profile("tiny")
        cfg = dataclasses.replace(cfg, trainer=dataclasses.replace(
            cfg.trainer, free_space_weight=weight))
        nerf = NerfEnsemble(city_scene_box(city), cfg, seed=0, map_name="boxes")
        for (rgb, depth), pose in zip(images, poses, strict=True):
            nerf.observe(rgb, depth, pose)
        nerf.train(150)
        grid = nerf.occupancy
        sigma = nerf.density(grid._random_points_in(grid.clear_cells(),
                                                    torch.Generator().manual_seed(1)),
                             reduce="max")
        floaters[weight] = float((sigma > grid.threshold).float().mean())
    assert floaters[0.3] < 0.5 * floaters[0.0], floaters


def test_sky_colour_learns_from_sky_pixels_only(scene):
    """A surface ray's leftover transmittance shows the sky colour, but must not teach it
    (on philly_cc it pulled the sky's blue from 0.90 to 0.79)."""
    nerf = _trained_on_one_image(scene)
    trainer = nerf.trainer
    batch = trainer._draw(0, nerf.buffer)
    field = nerf.fields[0]
    for sky_only in (False, True):
        field.zero_grad(set_to_none=True)
        keep = (batch["depth"] > 0) if not sky_only else (batch["depth"] <= 0)
        assert bool(keep.any())
        part = {k: (v[keep] if torch.is_tensor(v) and len(v) == len(keep) else v)
                for k, v in batch.items()}
        trainer._member_pass(field, part, depth_weight=1.0)
        grad = field.background.grad
        if sky_only:
            assert grad is not None and float(grad.abs().sum()) > 0
        else:
            assert grad is None or float(grad.abs().sum()) == 0.0
