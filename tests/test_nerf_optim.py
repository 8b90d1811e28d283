"""Sparse table gradients, the dense table Adam fed by them, and the lazy (touched-rows)
Adam of the cpu-fine profile."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from activescout.nerf.config import EncodingConfig
from activescout.nerf.encoding import PlaneEncoding, WeightedGather
from activescout.nerf.optim import LazyAdam, TableAdam
from activescout.nerf.trainer import grads_finite

ROWS, FEATURES = 50, 3


def _gather_grad(idx: torch.Tensor, w: torch.Tensor, upstream: torch.Tensor, sparse: bool
                 ) -> torch.Tensor:
    table = torch.nn.Parameter(torch.randn(ROWS, FEATURES, generator=torch.Generator()
                                           .manual_seed(0)))
    WeightedGather.apply(table, idx, w, sparse).backward(upstream)
    return table.grad


def test_sparse_gather_gradient_is_the_dense_one():
    gen = torch.Generator().manual_seed(1)
    idx = torch.randint(ROWS, (7, 4), generator=gen)  # repeated rows included
    w = torch.rand(7, 4, generator=gen)
    upstream = torch.randn(7, FEATURES, generator=gen)
    dense = _gather_grad(idx, w, upstream, sparse=False)
    sparse = _gather_grad(idx, w, upstream, sparse=True)
    assert sparse.is_sparse and not dense.is_sparse
    torch.testing.assert_close(sparse.to_dense(), dense)


def test_plane_encoding_uses_sparse_gradients_only_for_tables_larger_than_a_batch():
    enc = PlaneEncoding(np.zeros(3), np.array([64.0, 64.0, 32.0]),
                        EncodingConfig(plane_finest_m=1.0, z_levels=2),
                        torch.Generator().manual_seed(0))
    enc.sparse_grad = True
    enc(torch.rand(20, 3) * torch.tensor([64.0, 64.0, 32.0])).sum().backward()
    assert enc.plane_table.grad.is_sparse  # ~6000 rows, 20 x 6 x 4 corners gathered
    assert not enc.line_table.grad.is_sparse  # ~40 rows: a dense gradient is smaller


def _pair(seed: int = 0):
    """A table and a dense weight, copied for two optimisers."""
    gen = torch.Generator().manual_seed(seed)
    table, weight = torch.randn(ROWS, FEATURES, generator=gen), torch.randn(4, 2, generator=gen)
    return ([torch.nn.Parameter(table.clone()), torch.nn.Parameter(weight.clone())],
            [torch.nn.Parameter(table.clone()), torch.nn.Parameter(weight.clone())])


def _step(params, optimizer, rows: list[int], sparse: bool, scale: float = 1.0) -> None:
    table, weight = params
    idx = torch.tensor(rows)[:, None]
    out = WeightedGather.apply(table, idx, torch.ones(len(rows), 1), sparse)
    loss = (out * scale).square().sum() + (weight * scale).square().sum()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def test_lazy_adam_moves_touched_rows_as_adam_and_leaves_the_others():
    lazy_params, adam_params = _pair()
    start = lazy_params[0].detach().clone()
    lazy = LazyAdam(lazy_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15)
    adam = torch.optim.Adam(adam_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15)
    _step(lazy_params, lazy, [3, 3, 7], sparse=True)
    _step(adam_params, adam, [3, 3, 7], sparse=False)
    # first step: moments start at zero, so lazy and dense Adam agree everywhere
    torch.testing.assert_close(lazy_params[0], adam_params[0])
    torch.testing.assert_close(lazy_params[1], adam_params[1])
    after_first = lazy_params[0].detach().clone()
    _step(lazy_params, lazy, [7, 9], sparse=True, scale=2.0)
    _step(adam_params, adam, [7, 9], sparse=False, scale=2.0)
    # rows touched in both steps, and the dense weight, follow Adam exactly
    torch.testing.assert_close(lazy_params[0][[7, 9]], adam_params[0][[7, 9]])
    torch.testing.assert_close(lazy_params[1], adam_params[1])
    # row 3, touched only before, keeps its value (dense Adam's momentum moves it on)
    assert torch.equal(lazy_params[0][3], after_first[3])
    assert not torch.allclose(adam_params[0][3], after_first[3])
    untouched = [r for r in range(ROWS) if r not in (3, 7, 9)]
    assert torch.equal(lazy_params[0][untouched], start[untouched])


def test_lazy_adam_state_round_trips():
    params, twin = _pair()
    lazy = LazyAdam(params, lr=0.1)
    _step(params, lazy, [1, 2], sparse=True)
    with torch.no_grad():
        for a, b in zip(twin, params, strict=True):
            a.copy_(b)
    restored = LazyAdam(twin, lr=0.1)
    restored.load_state_dict(copy.deepcopy(lazy.state_dict()))  # as through a file
    _step(params, lazy, [2, 5], sparse=True)
    _step(twin, restored, [2, 5], sparse=True)
    for a, b in zip(params, twin, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_grads_finite_sees_a_bad_value_in_a_sparse_gradient(bad):
    table = torch.nn.Parameter(torch.zeros(ROWS, FEATURES))
    values = torch.ones(3, FEATURES)
    table.grad = torch.sparse_coo_tensor(torch.tensor([[1, 1, 4]]), values, table.shape,
                                         check_invariants=True)
    assert grads_finite([table])
    values[2, 1] = bad
    table.grad = torch.sparse_coo_tensor(torch.tensor([[1, 1, 4]]), values, table.shape,
                                         check_invariants=True)
    assert not grads_finite([table])


@pytest.mark.parametrize("fused", [True, False])
def test_table_adam_from_sparse_gradients_is_dense_adam_bit_for_bit(fused):
    table_params, adam_params = _pair()
    table_adam = TableAdam(table_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15, fused=fused)
    adam = torch.optim.Adam(adam_params, lr=0.1, betas=(0.9, 0.99), eps=1e-15, fused=fused)
    # different rows each step: a buffer not cleared after a step would carry its rows on
    for rows, scale in (([3, 3, 7], 1.0), ([7, 9], 2.0), ([1, 4, 4, 4], 0.5)):
        _step(table_params, table_adam, rows, sparse=True, scale=scale)
        _step(adam_params, adam, rows, sparse=False, scale=scale)
        for a, b in zip(table_params, adam_params, strict=True):
            assert torch.equal(a, b)
    assert not table_adam._dense[table_params[0]].any()  # zero again between steps


def test_table_adam_state_loads_into_torch_adam_and_back():
    params, twin = _pair()
    table_adam = TableAdam(params, lr=0.1, fused=True)
    _step(params, table_adam, [1, 2], sparse=True)
    with torch.no_grad():
        for a, b in zip(twin, params, strict=True):
            a.copy_(b)
    adam = torch.optim.Adam(twin, lr=0.1, fused=True)
    adam.load_state_dict(copy.deepcopy(table_adam.state_dict()))  # a checkpoint's state
    _step(params, table_adam, [2, 5], sparse=True)
    _step(twin, adam, [2, 5], sparse=False)
    for a, b in zip(params, twin, strict=True):
        assert torch.equal(a, b)
