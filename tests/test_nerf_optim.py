"""Table gradients summed by rows (RowGrad, with its fused CPU kernels), the dense table
Adam fed by them, and the lazy (touched-rows) Adam of the cpu profiles."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from activescout.nerf import kernels
from activescout.nerf.config import EncodingConfig
from activescout.nerf.encoding import PlaneEncoding, WeightedGather
from activescout.nerf.optim import LazyAdam, TableAdam, _adam
from activescout.nerf.rowgrad import RowGrad
from activescout.nerf.trainer import grads_finite

ROWS, FEATURES = 50, 3


def _gather_grad(idx: torch.Tensor, w: torch.Tensor, upstream: torch.Tensor,
                 dtype: torch.dtype = torch.float32, with_row_grad: bool = True
                 ) -> torch.Tensor:
    """The table gradient of a weighted gather: its RowGrad's buffer, or autograd's."""
    table = torch.nn.Parameter(torch.randn(ROWS, upstream.shape[-1], dtype=dtype,
                                           generator=torch.Generator().manual_seed(0)))
    row_grad = RowGrad(table) if with_row_grad else None
    WeightedGather.apply(table, idx, w.to(dtype), row_grad).backward(upstream.to(dtype))
    if row_grad is None:
        return table.grad
    assert table.grad is None and row_grad.pending
    return row_grad.buffer


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64],
                         ids=["cpu-kernel", "torch-expression"])
def test_row_grad_is_the_dense_gather_gradient_bit_for_bit(dtype):
    """float32 on CPU takes the fused kernel, float64 the torch expression used on other
    devices: both add the same products in the same order as ``index_add_``."""
    gen = torch.Generator().manual_seed(1)
    idx = torch.randint(ROWS, (2, 300, 4), generator=gen)  # repeated rows included
    w = torch.rand(2, 300, 4, generator=gen)
    upstream = torch.randn(2, 300, 8, generator=gen)
    dense = _gather_grad(idx, w, upstream, dtype, with_row_grad=False)
    assert torch.equal(_gather_grad(idx, w, upstream, dtype), dense)
    assert dense.abs().sum() > 0


def test_row_grad_clear_zeroes_what_was_added_and_forgets_it():
    table = torch.zeros(10_000, 2)  # large enough to be zeroed by rows
    row_grad = RowGrad(table)
    for rows in ([[3, 9], [3, 500]], [[7, 7]]):
        idx = torch.tensor(rows)
        row_grad.add(idx, torch.ones(idx.shape), torch.ones(len(rows), 2))
    assert row_grad.pending
    assert torch.equal(row_grad.touched_rows(), torch.tensor([3, 7, 9, 500]))
    assert row_grad.buffer[3].tolist() == [2.0, 2.0] and row_grad.buffer[7].tolist() == [2.0, 2.0]
    row_grad.clear()
    assert not row_grad.pending and not row_grad.buffer.any() and not row_grad.flags.any()
    assert len(row_grad.touched_rows()) == 0
    # a small table is zeroed whole: the same result
    small = RowGrad(torch.zeros(3, 2))
    small.add(torch.tensor([[0, 1], [1, 2]]), torch.ones(2, 2), torch.ones(2, 2))
    small.clear()
    assert not small.buffer.any() and not small.flags.any()


def test_flagged_rows_kernel_lists_the_set_flags_ascending():
    flags = np.zeros(20, dtype=np.uint8)
    flags[[5, 2, 19, 0]] = 1
    assert kernels.flagged_rows(flags).tolist() == [0, 2, 5, 19]
    assert kernels.flagged_rows(np.zeros(4, dtype=np.uint8)).tolist() == []


def _plane_encoding() -> PlaneEncoding:
    return PlaneEncoding(np.zeros(3), np.array([64.0, 48.0, 32.0]),
                         EncodingConfig(plane_finest_m=1.0, z_levels=2, init_scale=1.0),
                         torch.Generator().manual_seed(0))


def _plane_points(n: int = 300) -> torch.Tensor:
    gen = torch.Generator().manual_seed(3)
    points = torch.rand(n, 3, generator=gen) * torch.tensor([64.0, 48.0, 32.0])
    points[:4] = torch.tensor([[0.0, 0.0, 0.0], [64.0, 48.0, 32.0], [70.0, -3.0, 5.0],
                               [float("nan"), 1.0, 2.0]])  # the box's corners, outside, NaN
    return points


def test_plane_kernels_give_the_torch_paths_features_and_gradients():
    """The CPU kernels (the default on CPU) against the torch path (other devices): the
    same rows and weights, so features within rounding of the sum's order, and table
    gradients (dense, or through RowGrads) bit for bit."""
    enc, points = _plane_encoding(), _plane_points()
    upstream = torch.randn(len(points), enc.out_dim, generator=torch.Generator().manual_seed(4))
    local = enc.local(points)
    kernel_out, torch_out = enc(points), enc._forward_torch(local)
    torch.testing.assert_close(kernel_out, torch_out, rtol=1e-6, atol=1e-6)
    assert kernel_out.abs().sum() > 0
    kernel_out.backward(upstream)
    kernel_grads = [p.grad.clone() for p in (enc.plane_table, enc.line_table)]
    enc.zero_grad(set_to_none=True)
    enc._forward_torch(local).backward(upstream)
    for got, want in zip(kernel_grads, (enc.plane_table.grad, enc.line_table.grad),
                         strict=True):
        assert torch.equal(got, want) and want.abs().sum() > 0
    enc.zero_grad(set_to_none=True)
    row_grads = enc.use_row_grads()
    enc(points).backward(upstream)
    for table, want in zip((enc.plane_table, enc.line_table), kernel_grads, strict=True):
        assert table.grad is None
        assert torch.equal(row_grads[table].buffer, want)
        # every row with a gradient is flagged (a corner of weight 0 is flagged too)
        flagged = torch.zeros(len(want), dtype=torch.bool)
        flagged[row_grads[table].touched_rows()] = True
        assert (flagged | (want == 0).all(1)).all()
    assert not row_grads[enc.plane_table].flags.all()  # 300 points leave rows untouched


def test_adam_rows_kernel_is_torch_adam_on_those_rows():
    gen = torch.Generator().manual_seed(2)
    param, grad = torch.randn(30, 4, generator=gen), torch.randn(30, 4, generator=gen)
    m, v = torch.randn(30, 4, generator=gen) * 0.1, torch.rand(30, 4, generator=gen) * 0.1
    rows = torch.tensor([4, 0, 17])
    group = {"lr": 0.1, "betas": (0.9, 0.99), "eps": 1e-15}
    before = param.clone()
    want = [x.clone() for x in (param, m, v)]
    picked = [x[rows] for x in want]
    _adam(*picked, grad[rows], 3.0, group)
    for x, p in zip(want, picked, strict=True):
        x[rows] = p
    kernels.adam_rows(param.numpy(), m.numpy(), v.numpy(), grad.numpy(), rows.numpy(),
                      0.1, 0.9, 0.99, 1e-15, 3.0)
    for got, expected in zip((param, m, v), want, strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-6, atol=1e-7)
    untouched = [r for r in range(30) if r not in rows.tolist()]
    assert (param[rows] != before[rows]).all()
    assert torch.equal(param[untouched], before[untouched])


@pytest.mark.parametrize("path", ["cpu-kernels", "torch"])
def test_plane_encoding_tables_take_row_grads_once_asked(path):
    enc, points = _plane_encoding(), _plane_points(20)
    forward = enc if path == "cpu-kernels" else (lambda p: enc._forward_torch(enc.local(p)))
    forward(points).sum().backward()
    dense = {name: p.grad.clone() for name, p in enc.named_parameters()}
    enc.zero_grad(set_to_none=True)
    row_grads = enc.use_row_grads()
    forward(points).sum().backward()
    for name, p in enc.named_parameters():
        assert p.grad is None and row_grads[p].pending
        assert torch.equal(row_grads[p].buffer, dense[name])


def _pair(seed: int = 0):
    """A table and a dense weight, copied for two optimisers."""
    gen = torch.Generator().manual_seed(seed)
    table, weight = torch.randn(ROWS, FEATURES, generator=gen), torch.randn(4, 2, generator=gen)
    return ([torch.nn.Parameter(table.clone()), torch.nn.Parameter(weight.clone())],
            [torch.nn.Parameter(table.clone()), torch.nn.Parameter(weight.clone())])


def _step(params, optimizer, rows: list[int], row_grads: dict | None = None,
          scale: float = 1.0) -> None:
    table, weight = params
    idx = torch.tensor(rows)[:, None]
    row_grad = row_grads[table] if row_grads else None
    out = WeightedGather.apply(table, idx, torch.ones(len(rows), 1), row_grad)
    loss = (out * scale).square().sum() + (weight * scale).square().sum()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def _row_grads(params) -> dict:
    return {params[0]: RowGrad(params[0])}


def test_lazy_adam_moves_touched_rows_as_adam_and_leaves_the_others():
    lazy_params, adam_params = _pair()
    start = lazy_params[0].detach().clone()
    row_grads = _row_grads(lazy_params)
    lazy = LazyAdam(lazy_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15, row_grads=row_grads)
    adam = torch.optim.Adam(adam_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15)
    _step(lazy_params, lazy, [3, 3, 7], row_grads)
    _step(adam_params, adam, [3, 3, 7])
    # first step: moments start at zero, so lazy and dense Adam agree everywhere
    torch.testing.assert_close(lazy_params[0], adam_params[0])
    torch.testing.assert_close(lazy_params[1], adam_params[1])
    after_first = lazy_params[0].detach().clone()
    _step(lazy_params, lazy, [7, 9], row_grads, scale=2.0)
    _step(adam_params, adam, [7, 9], scale=2.0)
    # rows touched in both steps, and the dense weight, follow Adam
    torch.testing.assert_close(lazy_params[0][[7, 9]], adam_params[0][[7, 9]])
    torch.testing.assert_close(lazy_params[1], adam_params[1])
    # row 3, touched only before, keeps its value (dense Adam's momentum moves it on)
    assert torch.equal(lazy_params[0][3], after_first[3])
    assert not torch.allclose(adam_params[0][3], after_first[3])
    untouched = [r for r in range(ROWS) if r not in (3, 7, 9)]
    assert torch.equal(lazy_params[0][untouched], start[untouched])
    assert not row_grads[lazy_params[0]].pending and not row_grads[lazy_params[0]].buffer.any()


def test_lazy_adam_state_round_trips():
    params, twin = _pair()
    lazy = LazyAdam(params, lr=0.1, row_grads=(grads := _row_grads(params)))
    _step(params, lazy, [1, 2], grads)
    with torch.no_grad():
        for a, b in zip(twin, params, strict=True):
            a.copy_(b)
    restored = LazyAdam(twin, lr=0.1, row_grads=(twin_grads := _row_grads(twin)))
    restored.load_state_dict(copy.deepcopy(lazy.state_dict()))  # as through a file
    _step(params, lazy, [2, 5], grads)
    _step(twin, restored, [2, 5], twin_grads)
    for a, b in zip(params, twin, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_grads_finite_sees_a_bad_value_added_to_a_row_grad(bad):
    row_grad = RowGrad(torch.zeros(ROWS, FEATURES))
    upstream = torch.ones(3, FEATURES)
    row_grad.add(torch.tensor([[1], [1], [4]]), torch.ones(3, 1), upstream)
    assert grads_finite([], [row_grad])
    upstream[2, 1] = bad
    row_grad.add(torch.tensor([[1], [1], [4]]), torch.ones(3, 1), upstream)
    assert not grads_finite([], [row_grad])
    row_grad.clear()
    assert grads_finite([], [row_grad])


def test_zero_grad_drops_what_the_row_grads_hold():
    params, _ = _pair()
    row_grads = _row_grads(params)
    optimizer = TableAdam(params, row_grads=row_grads, lr=0.1)
    WeightedGather.apply(params[0], torch.tensor([[2]]), torch.ones(1, 1),
                         row_grads[params[0]]).sum().backward()
    assert row_grads[params[0]].pending
    optimizer.zero_grad()
    assert not row_grads[params[0]].pending and not row_grads[params[0]].buffer.any()


@pytest.mark.parametrize("fused", [True, False])
def test_table_adam_from_row_grads_is_dense_adam_bit_for_bit(fused):
    table_params, adam_params = _pair()
    row_grads = _row_grads(table_params)
    table_adam = TableAdam(table_params, row_grads=row_grads, lr=0.1, betas=(0.9, 0.99),
                           eps=1e-15, fused=fused)
    adam = torch.optim.Adam(adam_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15, fused=fused)
    # different rows each step: a buffer not cleared after a step would carry its rows on
    for rows, scale in (([3, 3, 7], 1.0), ([7, 9], 2.0), ([1, 4, 4, 4], 0.5)):
        _step(table_params, table_adam, rows, row_grads, scale=scale)
        _step(adam_params, adam, rows, scale=scale)
        for a, b in zip(table_params, adam_params, strict=True):
            assert torch.equal(a, b)
        assert not row_grads[table_params[0]].buffer.any()  # zero again between steps


def test_table_adam_state_loads_into_torch_adam_and_back():
    params, twin = _pair()
    row_grads = _row_grads(params)
    table_adam = TableAdam(params, row_grads=row_grads, lr=0.1, fused=True)
    _step(params, table_adam, [1, 2], row_grads)
    with torch.no_grad():
        for a, b in zip(twin, params, strict=True):
            a.copy_(b)
    adam = torch.optim.Adam(twin, lr=0.1, fused=True)
    adam.load_state_dict(copy.deepcopy(table_adam.state_dict()))  # a checkpoint's state
    _step(params, table_adam, [2, 5], row_grads)
    _step(twin, adam, [2, 5])
    for a, b in zip(params, twin, strict=True):
        assert torch.equal(a, b)
