"""k_smallest: the k smallest entries of each row, ties broken by index."""

import numpy as np
import pytest

from activescout.selection import k_smallest


def test_k_smallest_is_the_stable_sorts_first_k_with_ties_by_index():
    rng = np.random.default_rng(3)
    values = rng.integers(0, 6, size=(200, 40)).astype(float)  # ties everywhere
    for k in (1, 7, 20, 40):
        stable = np.sort(np.argsort(values, axis=1, kind="stable")[:, :k], axis=1)
        np.testing.assert_array_equal(k_smallest(values, k), stable)


def test_k_smallest_checks_k():
    with pytest.raises(ValueError, match="k must be in 1..3"):
        k_smallest(np.zeros((2, 3)), 4)
