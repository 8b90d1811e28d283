"""The k smallest entries of each row, the same on every CPU.

``np.argpartition`` returns some k indices of the k smallest values, but which ones at a
tie is up to the implementation, and numpy picks the implementation by the CPU it runs
on (its AVX-512 and AVX2 selection kernels order equal values differently). On the filter
grid ties are the rule, not the exception: the distances from one cell centre to the
others repeat by symmetry, and a uniform patch of a filter has equal weights. A choice
made among "the k nearest cells" would then differ between CPUs and so would the whole
run. :func:`k_smallest` takes the k-th smallest value (unique whatever the algorithm),
everything below it, and of the entries equal to it the first by index.
"""

from __future__ import annotations

import numpy as np


def k_smallest(values: np.ndarray, k: int) -> np.ndarray:
    """(rows, k) column indices of the ``k`` smallest entries of each row of the 2-D
    ``values`` (no NaN), ascending by index; at a tie the lower index wins."""
    values = np.asarray(values)
    rows, n = values.shape
    if not 0 < k <= n:
        raise ValueError(f"k must be in 1..{n}, got {k}")
    kth = np.partition(values, k - 1, axis=1)[:, k - 1 : k]  # (rows, 1)
    below = values < kth
    tied = values == kth
    room = k - below.sum(axis=1, keepdims=True)  # (rows, 1) ties still to take
    take = below | (tied & (np.cumsum(tied, axis=1) <= room))
    return np.nonzero(take)[1].reshape(rows, k)
