import numpy as np
import pytest

from activescout.belief.information import (
    gaussian_mixture_information,
    occupancy_information,
    scene_information_terms,
)


def test_agreeing_members_give_zero_information():
    mean = np.full((2, 3, 4, 4), 5.0)
    var = np.full((2, 3, 4, 4), 2.0)
    np.testing.assert_allclose(gaussian_mixture_information(mean, var, 1e-6), 0.0, atol=1e-12)
    np.testing.assert_allclose(occupancy_information(np.full((2, 3, 4, 4), 0.9)), 0.0, atol=1e-12)


def test_disagreement_raises_information_monotonically():
    var = np.full((2, 3, 8), 1.0)
    gaps = np.array([0.0, 1.0, 4.0])
    mean = np.stack([np.zeros((3, 8)), np.broadcast_to(gaps[:, None], (3, 8))])
    info = gaussian_mixture_information(mean, var, 1e-6)
    assert info[0] == pytest.approx(0.0) and info[0] < info[1] < info[2]
    # closed form: 0.5 log(1 + gap^2 / 4)
    np.testing.assert_allclose(info, 0.5 * np.log(1 + gaps**2 / 4))


def test_occupancy_disagreement_is_log_two_at_most():
    opacity = np.stack([np.ones((1, 5)), np.zeros((1, 5))])
    assert occupancy_information(opacity)[0] == pytest.approx(np.log(2.0))


def test_variance_floor_keeps_information_finite():
    mean = np.zeros((2, 1, 4))
    var = np.zeros((2, 1, 4))
    assert np.isfinite(gaussian_mixture_information(mean, var, 1e-4)).all()


def test_terms_from_batched_renders():
    rng = np.random.default_rng(0)
    k, p, h, w = 2, 5, 3, 3
    renders = {
        "rgb": rng.uniform(size=(k, p, h, w, 3)),
        "rgb_var": rng.uniform(size=(k, p, h, w)),
        "depth": rng.uniform(0, 100, (k, p, h, w)),
        "depth_var": rng.uniform(0, 10, (k, p, h, w)),
        "opacity": rng.uniform(size=(k, p, h, w)),
    }
    terms = scene_information_terms(renders)
    assert set(terms) == {"rgb", "depth", "occ"}
    assert all(v.shape == (p,) and np.all(v >= -1e-12) for v in terms.values())
