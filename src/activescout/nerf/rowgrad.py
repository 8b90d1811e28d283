"""A feature table's gradient, summed by rows into a buffer kept across steps.

A training step of 1024 rays touches a few ten thousand rows of tables with millions of
rows (cpu-fast on philly_cc: ~40 k of 770 k rows per member). Autograd would make a
fresh table-sized gradient every step (allocation, page faults, zeroing: 13 % of a
cpu-fast step once) or, sparse, a (gathered corners x features) tensor of products that
the optimiser then adds up. Instead the encodings' backward passes
(:mod:`activescout.nerf.encoding`) add their products straight into the table's
:class:`RowGrad`: a dense buffer, zero between steps, and a flag per row added to. The
optimisers (:mod:`activescout.nerf.optim`) read the buffer as the table's gradient
(all of it, or the flagged rows) and clear it, which zeroes only the flagged rows. The
table itself gets no ``.grad``.

On CPU the adds, the flagged-row scan and the zeroing are the kernels of
:mod:`activescout.nerf.kernels`; elsewhere (CUDA) the torch expressions below, which
give the same sums.
"""

from __future__ import annotations

import torch

from activescout.nerf import kernels

# a table this small is zeroed whole: one write beats finding its flagged rows
_SMALL_ROWS = 4096


class RowGrad:
    """The gradient of one (rows, features) table: ``buffer`` and ``flags`` (one byte
    per row, made on the first add) and whether anything was added since the last
    :meth:`clear`."""

    def __init__(self, table: torch.Tensor) -> None:
        self.table = table
        self.buffer: torch.Tensor | None = None
        self.flags: torch.Tensor | None = None
        self._upstream_sums: list[torch.Tensor] = []

    @property
    def pending(self) -> bool:
        return bool(self._upstream_sums)

    def open(self, upstream_sum: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The buffer and row flags to add the table's part of a backward pass into,
        whose incoming gradient sums to ``upstream_sum``: the encodings' interpolation
        weights are in [0, 1], so everything added is finite if that gradient is (its
        sum is kept for :meth:`finite`, not one of the products)."""
        if self.buffer is None:
            self.buffer = torch.zeros_like(self.table, memory_format=torch.contiguous_format)
            self.flags = torch.zeros(self.table.shape[0], dtype=torch.uint8,
                                     device=self.table.device)
        self._upstream_sums.append(upstream_sum)
        return self.buffer, self.flags

    def add(self, idx: torch.Tensor, w: torch.Tensor, grad: torch.Tensor) -> None:
        """``buffer[idx[..., c]] += w[..., c] * grad[...]``: idx and w (..., C), grad
        (..., F), the gradient of ``sum_c w[..., c] * table[idx[..., c]]``."""
        buffer, flags = self.open(grad.sum())
        corners, features = idx.shape[-1], grad.shape[-1]
        idx = idx.reshape(-1, corners).contiguous()
        w = w.reshape(-1, corners).to(buffer.dtype).contiguous()
        grad = grad.reshape(-1, features).to(buffer.dtype).contiguous()
        if kernels.applies(buffer, idx, w, grad):
            kernels.scatter_weighted_rows(buffer.numpy(), flags.numpy(), idx.numpy(),
                                          w.numpy(), grad.numpy())
        else:
            buffer.index_add_(0, idx.reshape(-1),
                              (grad[:, None, :] * w[:, :, None]).reshape(-1, features))
            flags.index_fill_(0, idx.reshape(-1), 1)

    def finite(self) -> bool:
        """Whether everything added since the last clear was finite."""
        return bool(torch.isfinite(torch.stack(self._upstream_sums).sum())) \
            if self._upstream_sums else True

    def touched_rows(self) -> torch.Tensor:
        """The rows added to since the last clear, ascending."""
        if self.flags is None:
            return torch.zeros(0, dtype=torch.long, device=self.table.device)
        if kernels.enabled and self.flags.device.type == "cpu":
            return torch.from_numpy(kernels.flagged_rows(self.flags.numpy()))
        return self.flags.nonzero().squeeze(1)

    def clear(self, rows: torch.Tensor | None = None) -> None:
        """Zero the buffer where it was added to (``rows``: those rows, if known)."""
        if self.pending:
            if self.buffer.shape[0] <= _SMALL_ROWS:
                self.buffer.zero_()
            else:
                rows = self.touched_rows() if rows is None else rows
                if kernels.applies(self.buffer, rows):
                    kernels.zero_rows(self.buffer.numpy(), rows.numpy())
                else:
                    self.buffer.index_fill_(0, rows, 0.0)
            self.flags.zero_()
        self._upstream_sums.clear()
