"""Adam for feature tables fed sparse gradients: over every entry (``TableAdam``) or over
the rows a step touched only (``LazyAdam``).

A training step of 1024 rays touches a few ten thousand rows of tables with millions
of rows (cpu-fast on philly_cc: ~33 k of 770 k rows per member), and dense Adam updates
every row every step. With cpu-fine's 1 m planes (48.5 M entries) that made a step 2.6x
dearer; lazily it costs about what cpu-fast's 12.4 M-entry step costs with dense fused
Adam (``python bench/bench_nerf.py --part throughput`` measures both in one run). On
cpu-fast's own tables it gains little (its row gathers and scatters miss the cache about
as long as the dense update streams), so cpu-fast keeps dense Adam.
Instant-NGP's optimiser skips untouched entries the same way; ``torch.optim.SparseAdam``
does too, but coalesces each sparse gradient by sorting it first, which costs as much
as the dense update here.

Tables get sparse gradients from :class:`activescout.nerf.encoding.WeightedGather`
(uncoalesced: one row index per gathered corner). ``TableAdam`` adds them into a dense
buffer kept across steps and runs torch's (fused) Adam on it, then zeroes the rows it
added to: autograd's dense gradient was a fresh table-sized tensor every step, whose
allocation, page faults and zeroing cost more than the scatter-add itself (13 % of a
cpu-fast step on one thread, torch.profiler), and the finiteness check summed the whole
table where the gathered rows' values suffice. ``LazyAdam`` scatter-adds them into a persistent
accumulator, finds the touched rows with one scan of a flag per row, and runs
Adam on those rows only; their moments and the step count used for bias correction are
kept as in ``torch.optim.Adam`` (same state keys, so checkpoints load in either). Dense
gradients (the MLP) get the ordinary Adam update on the whole tensor.

Both take ``map_fn(fn, items)`` to run the per-table work (independent tables: the
ensemble's MemberThreads runs them side by side); by default one after the other.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch.optim.adam import adam


def _in_turn(fn: Callable, items: list[tuple]) -> list:
    return [fn(*item) for item in items]


def _add_sparse_grad(buffers: dict[torch.Tensor, torch.Tensor], p: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """``p``'s sparse gradient added into its dense buffer (made on first use, kept
    across steps, zero between them): the buffer and the rows added to (with repeats)."""
    if p not in buffers:
        buffers[p] = torch.zeros_like(p)
    dense, rows = buffers[p], p.grad._indices()[0]
    dense.index_add_(0, rows, p.grad._values().to(dense.dtype))
    return dense, rows


class TableAdam(torch.optim.Adam):
    """``torch.optim.Adam`` (fused where asked) over every entry, the same update as with
    dense table gradients, bit for bit: a table's sparse gradient is added into a dense
    buffer kept across steps, which stands in as ``p.grad`` for the update and has the
    rows added to zeroed after it (a few hundred thousand rows, not the whole table).
    Each table's add, update and zeroing run as one ``map_fn`` item (side by side per
    member: one thread each beats one update over all tables on two threads, whose
    memory-bound kernels wait in OpenMP barriers); the other parameters then get
    ``Adam.step``."""

    def __init__(self, params, map_fn: Callable | None = None, **adam) -> None:
        super().__init__(params, **adam)
        self._dense: dict[torch.Tensor, torch.Tensor] = {}
        self._map = map_fn or _in_turn

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch.optim.Optimizer's contract
        tables = [(p, group) for group in self.param_groups for p in group["params"]
                  if p.grad is not None and p.grad.is_sparse]
        self._map(self._update_table, tables)
        return super().step(closure)  # the parameters with dense gradients

    def _update_table(self, p: torch.Tensor, group: dict) -> None:
        dense, rows = _add_sparse_grad(self._dense, p)
        p.grad = dense
        try:
            self._adam_on({**group, "params": [p]})
        finally:
            dense.index_fill_(0, rows, 0.0)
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


class LazyAdam(torch.optim.Optimizer):
    def __init__(self, params, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8, map_fn: Callable | None = None) -> None:
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})
        # per sparse parameter: gradient accumulator and touched-row flags, zero between steps
        self._acc: dict[torch.Tensor, torch.Tensor] = {}
        self._touched: dict[torch.Tensor, torch.Tensor] = {}
        self._map = map_fn or _in_turn

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102 - torch.optim.Optimizer's contract
        loss = closure() if closure is not None else None
        work = [(p, group) for group in self.param_groups for p in group["params"]
                if p.grad is not None]
        self._map(self._update, [item for item in work if item[0].grad.is_sparse])
        for p, group in work:
            if not p.grad.is_sparse:
                self._update(p, group)
        return loss

    def _update(self, p: torch.Tensor, group: dict) -> None:
        state = self.state[p]
        if not state:
            state["step"] = torch.zeros((), dtype=torch.float32)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["step"] += 1
        t = float(state["step"])
        if p.grad.is_sparse:
            rows, grad = self._touched_rows(p)
            moments = [state["exp_avg"].index_select(0, rows),
                       state["exp_avg_sq"].index_select(0, rows)]
            value = p.index_select(0, rows)
            _adam(value, *moments, grad, t, group)
            p.index_copy_(0, rows, value)
            state["exp_avg"].index_copy_(0, rows, moments[0])
            state["exp_avg_sq"].index_copy_(0, rows, moments[1])
        else:
            _adam(p, state["exp_avg"], state["exp_avg_sq"], p.grad, t, group)

    def _touched_rows(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The rows the sparse gradient of ``p`` touched, and their summed gradients."""
        acc, index = _add_sparse_grad(self._acc, p)
        if p not in self._touched:
            self._touched[p] = torch.zeros(p.shape[0], dtype=torch.bool, device=p.device)
        touched = self._touched[p]
        touched.index_fill_(0, index, True)
        rows = touched.nonzero().squeeze(1)
        grad = acc.index_select(0, rows)
        acc.index_fill_(0, rows, 0.0)
        touched.index_fill_(0, rows, False)
        return rows, grad


def _adam(value: torch.Tensor, exp_avg: torch.Tensor, exp_avg_sq: torch.Tensor,
          grad: torch.Tensor, t: float, group: dict) -> None:
    """One Adam update of ``value`` and its moments, in place (Kingma and Ba, Alg. 1)."""
    beta1, beta2 = group["betas"]
    exp_avg.lerp_(grad, 1.0 - beta1)
    exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
    denom = (exp_avg_sq / (1.0 - beta2**t)).sqrt_().add_(group["eps"])
    value.addcdiv_(exp_avg, denom, value=-group["lr"] / (1.0 - beta1**t))

