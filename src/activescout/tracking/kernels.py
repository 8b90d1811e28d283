"""Motion kernels for the grid Bayes filter's predict step.

A kernel is a small 2-D array over grid-cell offsets ``(dy, dx)`` (rows along y, as
the weights image ``weights.reshape(ny, nx)``), odd-sized, non-negative, summing to 1.
One predict step (one control step) convolves every filter with it.

Default: :func:`corner_ring_kernel`, the 5x5 kernel of the paper's reference code.
The paper's footnote (Sec. "Motion Model") argues *against* a Gaussian: after a
missed detection a symmetric Gaussian spreads the posterior evenly in all directions,
which "in practice leads to a large variance in the posterior", so it uses a kernel
whose mass leaves the origin along a few preferred directions. The reference kernel
is a ring (zero at the centre, mass two cells out), and it is the one that produced
the paper's Table II, so it is our default for reproducing those numbers. Its
per-axis variance is about 2.4 cells^2 per step, so over one planning step (30
control steps) the posterior widens by about 8 cells, the same order as a target
that walks one edge per control step. :func:`gaussian_kernel` is the symmetric
alternative the footnote compares against.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# Rows of the reference code's 5x5 ring (upper half and the middle row); the lower
# half mirrors the upper.
_RING_ROWS = (
    (0.039, 0.056, 0.064, 0.056, 0.039),
    (0.056, 0.023, 0.012, 0.023, 0.056),
    (0.064, 0.012, 0.000, 0.012, 0.064),
)


def corner_ring_kernel() -> np.ndarray:
    """The reference code's 5x5 ring kernel, (5, 5), normalised to sum 1."""
    top = np.array(_RING_ROWS)
    kernel = np.vstack([top, top[1::-1]])
    return kernel / kernel.sum()


def gaussian_kernel(sigma_cells: float = 1.0, size: int | None = None) -> np.ndarray:
    """Isotropic Gaussian over cell offsets, (size, size), normalised to sum 1.

    ``sigma_cells``: standard deviation in cells; ``size``: odd side length, default
    the smallest odd number covering +-3 sigma.
    """
    if sigma_cells <= 0:
        raise ValueError(f"sigma_cells must be positive, got {sigma_cells}")
    if size is None:
        size = 2 * int(np.ceil(3 * sigma_cells)) + 1
    if size < 1 or size % 2 == 0:
        raise ValueError(f"kernel size must be a positive odd number, got {size}")
    r = np.arange(size) - size // 2
    g = np.exp(-0.5 * (r / sigma_cells) ** 2)
    kernel = np.outer(g, g)
    return kernel / kernel.sum()


#: Kernels by name; ``DEFAULT_KERNEL`` names the default.
KERNELS: dict[str, Callable[[], np.ndarray]] = {
    "ring": corner_ring_kernel,
    "gaussian": gaussian_kernel,
}
DEFAULT_KERNEL = "ring"


def make_kernel(name: str = DEFAULT_KERNEL) -> np.ndarray:
    """A kernel from :data:`KERNELS` by name."""
    try:
        return KERNELS[name]()
    except KeyError:
        raise ValueError(
            f"unknown motion kernel {name!r}; choose one of {', '.join(sorted(KERNELS))}"
        ) from None


def validate_kernel(kernel: np.ndarray) -> np.ndarray:
    """``kernel`` as a normalised float array, or ValueError saying what is wrong."""
    kernel = np.asarray(kernel, dtype=np.float64)
    if kernel.ndim != 2 or kernel.shape[0] % 2 == 0 or kernel.shape[1] % 2 == 0:
        raise ValueError(f"a motion kernel is a 2-D array with odd sides, got shape {kernel.shape}")
    if np.any(kernel < 0) or not np.isfinite(kernel).all() or kernel.sum() <= 0:
        raise ValueError("a motion kernel must be finite, non-negative and not all zero")
    return kernel / kernel.sum()
