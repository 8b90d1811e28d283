"""Adam for feature tables whose gradients come as ``RowGrad`` buffers
(:mod:`activescout.nerf.rowgrad`): over every entry (``TableAdam``) or over the rows a
step touched only (``LazyAdam``).

A training step of 1024 rays touches a few ten thousand rows of tables with millions
of rows (cpu-fast on philly_cc: ~40 k of 770 k rows per member), and dense Adam updates
every row every step: with cpu-fine's 1 m planes (48.5 M entries) a step costs 1.4x
what it costs lazily, with cpu-fast's 12.4 M entries 1.03x (both cores; ``python
bench/bench_nerf.py --part throughput`` measures both in one run). Instant-NGP's
optimiser skips untouched entries the same way; ``torch.optim.SparseAdam`` does too, but
coalesces each sparse gradient by sorting it first, which costs as much as the dense
update here.

``TableAdam`` lends a table's ``RowGrad`` buffer to torch's (fused) Adam as ``p.grad``,
then clears it (zeroing only the rows added to): the same update as with dense table
gradients, bit for bit. ``LazyAdam`` runs Adam on the distinct rows added to only
(on CPU one fused kernel, :mod:`activescout.nerf.kernels`); their moments and the step
count used for bias correction are kept as in ``torch.optim.Adam`` (same state keys, so
checkpoints load in either). Parameters with ordinary gradients (the MLP) get the
ordinary Adam update on the whole tensor. Both clear the ``RowGrad`` buffers in
``zero_grad`` too (a refused step's gradients are dropped with the others').

Both take ``map_fn(fn, items)`` to run the per-table work (independent tables: the
ensemble's MemberThreads runs them side by side); by default one after the other.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from torch.optim.adam import adam

from activescout.nerf import kernels
from activescout.nerf.rowgrad import RowGrad


def _in_turn(fn: Callable, items: list[tuple]) -> list:
    return [fn(*item) for item in items]


class _RowGrads:
    """What both optimisers do with the tables' ``RowGrad`` buffers."""

    _row_grads: Mapping[torch.Tensor, RowGrad]

    def _pending_tables(self) -> list[tuple[torch.Tensor, dict, RowGrad]]:
        return [(p, group, self._row_grads[p]) for group in self.param_groups
                for p in group["params"] if p in self._row_grads and self._row_grads[p].pending]

    def zero_grad(self, set_to_none: bool = True) -> None:  # noqa: D102 - Optimizer's
        super().zero_grad(set_to_none)
        for row_grad in self._row_grads.values():
            row_grad.clear()


class TableAdam(_RowGrads, torch.optim.Adam):
    """``torch.optim.Adam`` (fused where asked) over every entry, the same update as with
    dense table gradients, bit for bit: a table's ``RowGrad`` buffer stands in as
    ``p.grad`` for the update and is cleared after it (a few hundred thousand rows
    zeroed, not the whole table). Each table's update and clearing run as one ``map_fn``
    item (side by side per member: one thread each beats one update over all tables on
    two threads, whose memory-bound kernels wait in OpenMP barriers); the other
    parameters then get ``Adam.step``."""

    def __init__(self, params, row_grads: Mapping[torch.Tensor, RowGrad] | None = None,
                 map_fn: Callable | None = None, **adam) -> None:
        super().__init__(params, **adam)
        self._row_grads = row_grads or {}
        self._map = map_fn or _in_turn

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch.optim.Optimizer's contract
        self._map(self._update_table, self._pending_tables())
        return super().step(closure)  # the parameters with ordinary gradients

    def _update_table(self, p: torch.Tensor, group: dict, row_grad: RowGrad) -> None:
        p.grad = row_grad.buffer
        try:
            self._adam_on({**group, "params": [p]})
        finally:
            row_grad.clear()
            p.grad = None  # updated: ``Adam.step`` skips it

    def _adam_on(self, group: dict) -> None:
        """The body of ``torch.optim.Adam.step`` for one group."""
        params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, steps = [], [], [], [], [], []
        has_complex = self._init_group(group, params, grads, exp_avgs, exp_avg_sqs,
                                       max_exp_avg_sqs, steps)
        beta1, beta2 = group["betas"]
        adam(
            params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, steps,
            amsgrad=group["amsgrad"], has_complex=has_complex, beta1=beta1, beta2=beta2,
            lr=group["lr"], weight_decay=group["weight_decay"], eps=group["eps"],
            maximize=group["maximize"], foreach=group["foreach"],
            capturable=group["capturable"], differentiable=group["differentiable"],
            fused=group["fused"], grad_scale=getattr(self, "grad_scale", None),
            found_inf=getattr(self, "found_inf", None),
            decoupled_weight_decay=group["decoupled_weight_decay"])


class LazyAdam(_RowGrads, torch.optim.Optimizer):
    def __init__(self, params, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, row_grads: Mapping[torch.Tensor, RowGrad] | None = None,
                 map_fn: Callable | None = None) -> None:
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})
        self._row_grads = row_grads or {}
        self._map = map_fn or _in_turn

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch.optim.Optimizer's contract
        loss = closure() if closure is not None else None
        self._map(self._update_rows, self._pending_tables())
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is not None:
                    exp_avg, exp_avg_sq = self._moments(p)
                    _adam(p, exp_avg, exp_avg_sq, p.grad, float(self.state[p]["step"]), group)
        return loss

    def _moments(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``p``'s moments, with its step count advanced (made on the first step)."""
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["step"] += 1
        return state["exp_avg"], state["exp_avg_sq"]

    def _update_rows(self, p: torch.Tensor, group: dict, row_grad: RowGrad) -> None:
        exp_avg, exp_avg_sq = self._moments(p)
        t = float(self.state[p]["step"])
        rows = row_grad.touched_rows()
        try:
            if kernels.applies(p, exp_avg, exp_avg_sq) and p.is_contiguous():
                beta1, beta2 = group["betas"]
                kernels.adam_rows(p.detach().numpy(), exp_avg.numpy(), exp_avg_sq.numpy(),
                                  row_grad.buffer.numpy(), rows.numpy(), group["lr"], beta1,
                                  beta2, group["eps"], t)
                return
            moments = [exp_avg.index_select(0, rows), exp_avg_sq.index_select(0, rows)]
            value = p.index_select(0, rows)
            _adam(value, *moments, row_grad.buffer.index_select(0, rows), t, group)
            p.index_copy_(0, rows, value)
            exp_avg.index_copy_(0, rows, moments[0])
            exp_avg_sq.index_copy_(0, rows, moments[1])
        finally:
            row_grad.clear(rows)


def _adam(value: torch.Tensor, exp_avg: torch.Tensor, exp_avg_sq: torch.Tensor,
          grad: torch.Tensor, t: float, group: dict) -> None:
    """One Adam update of ``value`` and its moments, in place (Kingma and Ba, Alg. 1)."""
    beta1, beta2 = group["betas"]
    exp_avg.lerp_(grad, 1.0 - beta1)
    exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
    denom = (exp_avg_sq / (1.0 - beta2**t)).sqrt_().add_(group["eps"])
    value.addcdiv_(exp_avg, denom, value=-group["lr"] / (1.0 - beta1**t))

