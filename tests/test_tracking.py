"""Grid Bayes filters and the multi-target tracker on a small box city."""

import numpy as np
import pytest

from activescout.maps.synthetic import box_city
from activescout.tracking import (
    KERNELS,
    MOTION_RULES,
    GridBayesFilter,
    MultiTargetTracker,
    corner_ring_kernel,
    gaussian_kernel,
    make_kernel,
)


@pytest.fixture(scope="module")
def city():
    # 40 x 40 cells of 10 m over [-200, 200]^2, two buildings.
    return box_city([(-60, -60, -20, 60, 40), (40, -100, 100, -40, 30)])


def region_mask(grid, x0, x1, y0, y1):
    c = grid.centres_m
    return (c[:, 0] >= x0) & (c[:, 0] <= x1) & (c[:, 1] >= y0) & (c[:, 1] <= y1)


def test_kernels_are_normalised_and_symmetric():
    ring = corner_ring_kernel()
    assert ring.shape == (5, 5) and ring[2, 2] == 0
    assert ring.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(ring, ring.T)
    np.testing.assert_allclose(ring, ring[::-1, ::-1])
    g = gaussian_kernel(1.5)
    assert g.shape == (11, 11) and g.sum() == pytest.approx(1.0)
    assert g.argmax() == g.size // 2
    assert set(KERNELS) >= {"ring", "gaussian"}
    with pytest.raises(ValueError, match="unknown motion kernel"):
        make_kernel("nope")


@pytest.mark.parametrize("kernel", ["ring", "gaussian"])
def test_predict_conserves_mass_and_keeps_buildings_empty(city, kernel):
    grid = city.grid
    bank = GridBayesFilter(grid, 3, make_kernel(kernel))
    rng = np.random.default_rng(0)
    vis = rng.random(grid.n_cells)
    for step in range(20):
        bank.predict()
        bank.update(vis * (step % 2), {1: np.array([150.0, 150.0])} if step == 4 else {})
        w = bank.weights
        np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)
        assert np.all(w[:, grid.inside_building] == 0)
        assert np.all(w >= 0)


def test_initial_prior_is_uniform_over_free_cells(city):
    bank = GridBayesFilter(city.grid, 2, corner_ring_kernel())
    w = bank.weights
    free = city.grid.free
    np.testing.assert_allclose(w[:, free], 1.0 / free.sum())
    assert bank.add_filter() == 2 and bank.n_filters == 3
    np.testing.assert_allclose(bank.weights[2], w[0])


def test_detection_collapses_posterior_near_detection(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 2, corner_ring_kernel())
    z = np.array([123.0, -47.0])
    vis = region_mask(grid, 50, 200, -120, 20).astype(float)
    a = bank.weights[1, vis > 0].sum()
    bank.update(vis, {0: z})
    est = bank.estimate()
    assert np.linalg.norm(est[0] - z) < 5.0
    near = np.linalg.norm(grid.centres_m - z, axis=1) < 15.0
    assert bank.weights[0, near].sum() > 0.99
    # The other filter only saw the miss: the visible region drained.
    expected = 0.05 * a / (0.05 * a + 1 - a)  # Bayes with p_d = 0.95
    assert bank.weights[1, vis > 0].sum() == pytest.approx(expected)


def test_repeated_misses_drain_a_region(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 1, corner_ring_kernel(), detect_prob=0.95)
    seen = region_mask(grid, 100, 200, 100, 200)
    before = bank.weights[0, seen].sum()
    masses = []
    for _ in range(5):
        bank.update(seen, {})
        masses.append(bank.weights[0, seen].sum())
    assert before > 0.05
    assert np.all(np.diff(masses) < 0)
    assert masses[-1] < 1e-5
    # Soft visibility drains less than hard visibility.
    soft = GridBayesFilter(grid, 1, corner_ring_kernel())
    soft.update(0.5 * seen, {})
    assert bank.weights[0, seen].sum() < soft.weights[0, seen].sum() < before


def test_estimate_of_a_stationary_seen_target_converges(city):
    grid = city.grid
    rng = np.random.default_rng(1)
    target = np.array([145.0, 75.0])
    bank = GridBayesFilter(grid, 1, corner_ring_kernel())
    view = region_mask(grid, 80, 200, 20, 160)
    errors = []
    for _ in range(60):
        bank.predict()
        detected = rng.random() < 0.95
        bank.update(view, {0: target} if detected else {})
        errors.append(np.linalg.norm(bank.estimate()[0] - target))
    assert errors[0] < 10.0
    assert max(errors[10:]) < 10.0  # a missed detection does not lose it


@pytest.mark.parametrize("rule", ["mass-keeping", "masked"])
def test_filters_on_the_walkable_cells_put_no_mass_in_a_sealed_courtyard(courtyard_city,
                                                                          rule):
    """With ``support`` the priors, the motion step and the updates stay on the cells a
    target can be in; without it a sealed courtyard holds its share of every prior."""
    grid, walkable = courtyard_city.grid, courtyard_city.walkable
    sealed = grid.free & ~walkable
    on_free = GridBayesFilter(grid, 1, corner_ring_kernel(), motion_rule=rule)
    on_walkable = GridBayesFilter(grid, 1, corner_ring_kernel(), motion_rule=rule,
                                  support=walkable)
    np.testing.assert_allclose(on_walkable.weights[0, walkable], 1.0 / walkable.sum())
    assert on_free.weights[0, sealed].sum() == pytest.approx(sealed.sum() / grid.free.sum())
    near_wall = {0: np.array([90.0, 130.0])}  # in the west wall: the nearest cells are free
    for bank in (on_free, on_walkable):
        bank.add_filter()
        for step in range(12):
            bank.predict()
            bank.update(region_mask(grid, -200, 0, -200, 200), near_wall if step == 3 else {})
    assert on_free.weights[:, sealed].sum(axis=1).min() > 1e-4  # the masked rule drains it
    assert np.all(on_walkable.weights[:, ~walkable] == 0)
    np.testing.assert_allclose(on_walkable.weights.sum(axis=1), 1.0, rtol=1e-12)
    with pytest.raises(ValueError, match="subset"):
        GridBayesFilter(grid, 1, corner_ring_kernel(), support=np.ones(grid.n_cells, bool))


def test_all_zero_row_resets_to_uniform(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 1, corner_ring_kernel(), detect_prob=1.0)
    bank.update(np.ones(grid.n_cells), {})  # everything seen, nothing found: no mass left
    np.testing.assert_allclose(bank.weights[0], grid.free / grid.free.sum())
    # A detection inside a building goes to the nearest free cells.
    bank.update(np.zeros(grid.n_cells), {0: np.array([-40.0, 0.0])})
    assert abs(bank.estimate()[0, 1]) < 10.0
    assert bank.weights[0, grid.inside_building].sum() == 0


def test_update_validates_inputs(city):
    bank = GridBayesFilter(city.grid, 1, corner_ring_kernel())
    with pytest.raises(ValueError, match="shape"):
        bank.update(np.zeros(3), {})
    with pytest.raises(ValueError, match="rows"):
        bank.update(np.zeros(city.grid.n_cells), {5: np.zeros(2)})


def test_tracker_spare_logic(city):
    grid = city.grid
    tracker = MultiTargetTracker(grid, corner_ring_kernel())
    assert tracker.row_target_ids == [None]
    view = region_mask(grid, 100, 200, 100, 200)
    tracker.step(view, {})
    spare_before = tracker.filter_weights()[0].copy()
    assert spare_before[view].sum() < 0.01  # the spare learns from misses too

    z7 = np.array([150.0, 150.0])
    tracker.step(view, {7: z7})
    assert tracker.row_target_ids == [7, None]
    w = tracker.filter_weights()
    assert w.shape == (2, grid.n_cells)
    # The new spare is uniform, except that this step's view drained it.
    assert w[1, view].sum() < 0.01
    np.testing.assert_allclose(w[1, ~view & grid.free], w[1, ~view & grid.free][0])

    # Two new ids at once: each takes a spare; one spare is left.
    tracker.step(view, {3: np.array([120.0, 180.0]), 9: np.array([190.0, 110.0]), 7: z7})
    assert tracker.row_target_ids == [7, 3, 9, None]
    assert tracker.found_ids == [7, 3, 9]
    est = tracker.estimates([7, 3, 9, 42])
    assert est.shape == (4, 2)
    np.testing.assert_allclose(est[0], z7, atol=5)
    np.testing.assert_allclose(est[1], [120, 180], atol=5)
    # Never found: the spare's posterior mean.
    np.testing.assert_allclose(est[3], tracker.bank.estimate()[-1])
    assert tracker.estimates([]).shape == (0, 2)


@pytest.mark.parametrize("spare_prior", ["uniform", "inherit"])
def test_a_fresh_spare_forgets_or_keeps_the_misses_so_far(city, spare_prior):
    grid = city.grid
    tracker = MultiTargetTracker(grid, corner_ring_kernel(), spare_prior=spare_prior)
    early = region_mask(grid, -200, -100, -200, -100)  # seen before any target is found
    late = region_mask(grid, 100, 200, 100, 200)  # seen when the first one is
    tracker.step(early, {}, predict=False)
    before = tracker.filter_weights()[0].copy()
    tracker.step(late, {7: np.array([150.0, 150.0])}, predict=False)
    spare = tracker.filter_weights()[1]
    assert spare[late].sum() < 0.01  # this step's misses, under either rule
    if spare_prior == "uniform":  # the early misses forgotten: as much mass as anywhere
        np.testing.assert_allclose(spare[early & grid.free].sum() / (early & grid.free).sum(),
                                   spare[grid.free & ~late].mean(), rtol=1e-9)
    else:  # the old spare's belief, times this step's misses
        expected = np.where(late, before * 0.05, before)
        np.testing.assert_allclose(spare, expected / expected.sum(), atol=1e-15)
        assert spare[early].sum() < 0.01
    with pytest.raises(ValueError, match="spare prior"):
        MultiTargetTracker(grid, corner_ring_kernel(), spare_prior="fresh")


def test_rows_to_score_count_the_spare_once_per_target_not_found(city):
    grid = city.grid
    tracker = MultiTargetTracker(grid, corner_ring_kernel())
    view = region_mask(grid, 100, 200, 100, 200)
    tracker.step(view, {7: np.array([150.0, 150.0])})  # rows: target 7, the spare
    w = tracker.filter_weights()
    np.testing.assert_array_equal(tracker.rows_to_score(w), w)  # no count known
    rows = tracker.rows_to_score(w, known_targets=4)  # 3 not found: the spare thrice
    np.testing.assert_array_equal(rows, w[[0, 1, 1, 1]])
    tracker.step(view, {3: np.array([120.0, 180.0]), 9: np.array([190.0, 110.0]),
                        5: np.array([130.0, 130.0])})
    w = tracker.filter_weights()
    np.testing.assert_array_equal(tracker.rows_to_score(w, known_targets=4), w[:4])  # no spare


def test_tracker_step_without_prediction_keeps_a_detection_sharp(city):
    grid = city.grid
    nothing = np.zeros(grid.n_cells)
    spread = {}
    for predict in (True, False):
        tracker = MultiTargetTracker(grid, corner_ring_kernel())
        tracker.step(nothing, {0: np.array([150.0, 150.0])})
        before = tracker.filter_weights()[0].copy()
        tracker.step(nothing, {}, predict=predict)
        after = tracker.filter_weights()[0]
        spread[predict] = np.abs(after - before).sum()
    assert spread[False] == pytest.approx(0.0, abs=1e-12)
    assert spread[True] > 0.1


# --- motion rules and estimators ----------------------------------------------------------


def test_mass_keeping_sends_a_cells_mass_to_its_free_neighbours_only(city):
    """One step of mass at a cell beside a building: the kernel, renormalised over the
    free cells it reaches, and nothing anywhere else."""
    grid = city.grid
    ny, nx = grid.shape
    free = grid.free.reshape(ny, nx)
    kernel = corner_ring_kernel()
    # a free cell with a building cell two cells away (inside the ring's reach)
    iy, ix = next((y, x) for y in range(2, ny - 2) for x in range(2, nx - 2)
                  if free[y, x] and not free[y - 2:y + 3, x - 2:x + 3].all())
    bank = GridBayesFilter(grid, 1, kernel, detection_sigma_m=0.1)
    bank.update(np.zeros(grid.n_cells), {0: grid.centres_m[iy * nx + ix]})
    assert bank.weights[0, iy * nx + ix] == pytest.approx(1.0)
    bank.predict()
    expected = np.zeros((ny, nx))
    expected[iy - 2:iy + 3, ix - 2:ix + 3] = kernel * free[iy - 2:iy + 3, ix - 2:ix + 3]
    expected /= expected.sum()
    np.testing.assert_allclose(bank.weights[0].reshape(ny, nx), expected, atol=1e-12)


@pytest.mark.parametrize("rule", MOTION_RULES)
def test_every_motion_rule_keeps_rows_normalised(city, rule):
    bank = GridBayesFilter(city.grid, 2, corner_ring_kernel(), motion_rule=rule)
    bank.update(np.zeros(city.grid.n_cells), {0: np.array([150.0, 150.0])})
    for _ in range(5):
        bank.predict()
    np.testing.assert_allclose(bank.weights.sum(axis=1), 1.0, rtol=1e-12)
    in_buildings = bank.weights[:, city.grid.inside_building].sum()
    assert (in_buildings > 0) == (rule == "unmasked")
    with pytest.raises(ValueError, match="unknown motion rule"):
        GridBayesFilter(city.grid, 1, corner_ring_kernel(), motion_rule="teleport")


@pytest.mark.slow  # ~8 s; the fast loop keeps the motion rules' unit tests on the box city
def test_mass_keeping_drifts_least_on_philly(capsys):
    """Targets found once, then predicts with nothing in view, on a real map: the
    estimate should stay where the target was, and the mass-keeping rule keeps it
    closest (the masked rule pushes mass into open areas, the unmasked one into
    buildings). 40 random free cells, one filter each, the whole bank at once."""
    from activescout.maps import load_city

    grid = load_city("philly_cc").grid
    rng = np.random.default_rng(0)
    starts = rng.choice(np.flatnonzero(grid.free), size=40, replace=False)
    drift_m = {}
    for rule in MOTION_RULES:
        bank = GridBayesFilter(grid, len(starts), corner_ring_kernel(), motion_rule=rule)
        bank.update(np.zeros(grid.n_cells), dict(enumerate(grid.centres_m[starts])))
        drift_m[rule] = []
        for _ in range(3):
            for _ in range(30):
                bank.predict()
            error = np.linalg.norm(bank.estimate() - grid.centres_m[starts], axis=1)
            drift_m[rule].append(float(error.mean()))
    with capsys.disabled():
        print("\nmean drift of the posterior mean after 30 / 60 / 90 predicts (m): " + "; ".join(
            f"{rule} " + " / ".join(f"{d:.1f}" for d in drift) for rule, drift in drift_m.items()
        ))
    for step in range(3):
        keep = drift_m["mass-keeping"][step]
        assert keep < drift_m["masked"][step] and keep < drift_m["unmasked"][step]


def test_top500_estimator_is_the_renormalised_mean_of_the_heaviest_cells(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 3, corner_ring_kernel())
    rng = np.random.default_rng(1)
    for _ in range(3):
        bank.update(rng.random(grid.n_cells))
    w = bank.weights
    top = np.argsort(w, axis=1)[:, -500:]
    tw = np.take_along_axis(w, top, axis=1)
    expected = np.einsum("fk,fkd->fd", tw / tw.sum(axis=1, keepdims=True), grid.centres_m[top])
    np.testing.assert_allclose(bank.estimate("top500"), expected, rtol=1e-12)
    np.testing.assert_allclose(bank.estimate("mean"), w @ grid.centres_m)
    assert not np.allclose(bank.estimate("top500"), bank.estimate("mean"))
    with pytest.raises(ValueError, match="unknown estimator"):
        bank.estimate("mode")


def test_top500_estimator_takes_the_lowest_cells_at_a_tie(city):
    """A fresh filter is uniform: every cell ties, and the 500 cells must be the same on
    every CPU (numpy's selection kernel, which differs between CPUs, does not choose
    them): the first 500 free cells in grid order."""
    grid = city.grid
    bank = GridBayesFilter(grid, 1, corner_ring_kernel())
    first = np.flatnonzero(grid.free)[:500]
    np.testing.assert_allclose(bank.estimate("top500")[0], grid.centres_m[first].mean(axis=0))


def test_median_estimator_minimises_the_expected_distance(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 2, corner_ring_kernel())
    rng = np.random.default_rng(2)
    for _ in range(3):
        bank.update(rng.random(grid.n_cells))
    w = bank.weights
    median = bank.estimate("median")

    def expected_distance(points):  # (F, 2) -> (F,)
        return (w * np.linalg.norm(grid.centres_m[None] - points[:, None], axis=-1)).sum(1)

    best = expected_distance(median)
    assert np.all(best <= expected_distance(bank.estimate("mean")))
    for offset in ([5.0, 0.0], [0.0, -5.0], [-3.0, 4.0]):  # a local minimum too
        assert np.all(best <= expected_distance(median + np.array(offset)) + 1e-9)


def test_median_of_a_split_posterior_sits_at_the_heavier_part(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 1, corner_ring_kernel())
    heavy, light = grid.centres_m[[grid.n_cells // 3, 2 * grid.n_cells // 3]]
    w = np.zeros(grid.n_cells)
    w[[grid.n_cells // 3, 2 * grid.n_cells // 3]] = (0.7, 0.3)
    bank._weights = w[None]
    np.testing.assert_allclose(bank.estimate("median")[0], heavy, atol=1.0)
    np.testing.assert_allclose(bank.estimate("mean")[0], 0.7 * heavy + 0.3 * light)


def test_reference_negative_update_zeroes_a_shared_random_40_percent_of_visible_cells(city):
    grid = city.grid
    bank = GridBayesFilter(grid, 3, corner_ring_kernel(), negative_update="reference")
    vis = region_mask(grid, -200, 0, -200, 200) & grid.free
    z = np.array([150.0, 150.0])
    bank.update(vis.astype(float), {2: z}, rng=np.random.default_rng(0))
    w = bank.weights
    zeroed = w[0] == 0
    np.testing.assert_array_equal(zeroed, w[1] == 0)  # one draw shared by the filters
    assert not zeroed[~vis & grid.free].any()
    assert zeroed[vis].mean() == pytest.approx(1 - 0.95**10, abs=0.05)
    # the detection's cell gets 1 - draw / 10 (>= 0.6) against 1 / N for the others
    cell = grid.cell_of(z)
    assert w[2, cell] / np.median(w[2, w[2] > 0]) > 0.5 * grid.free.sum()
    with pytest.raises(ValueError, match="needs an rng"):
        bank.update(vis.astype(float))


def test_predicted_weights_leave_the_filters_as_they_are(city):
    bank = GridBayesFilter(city.grid, 2, corner_ring_kernel())
    bank.update(np.zeros(city.grid.n_cells), {0: np.array([150.0, 150.0])})
    before = bank.weights.copy()
    ahead = bank.predicted(7)
    np.testing.assert_array_equal(bank.weights, before)
    for _ in range(7):
        bank.predict()
    np.testing.assert_allclose(ahead, bank.weights, atol=1e-15)
