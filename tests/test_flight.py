"""The flight cost: what a view's seen cells widen the filters in the targets' next move."""

import numpy as np
import scipy.sparse as sp

from activescout.planning.flight import FlightModel, flight_cost, spread_entropy

CELL_M = 10.0
N = 21
XY_M = np.stack([np.arange(N) * CELL_M, np.zeros(N)], axis=1)  # a row of cells on x


def scatter(seen):
    """A toy hiding rule: a target on a seen cell goes half to the nearest unseen cell on
    each side (the seen run's two ends); one on an unseen cell stays."""
    rows, cols, probs = [], [], []
    for s in range(N):
        if not seen[s]:
            rows, cols, probs = rows + [s], cols + [s], probs + [1.0]
            continue
        left = next((c for c in range(s, -1, -1) if not seen[c]), s)
        right = next((c for c in range(s, N) if not seen[c]), s)
        rows, cols, probs = rows + [s, s], cols + [left, right], probs + [0.5, 0.5]
    return sp.csr_matrix((probs, (rows, cols)), shape=(N, N))


def model(seen=None):
    seen = np.zeros(N, dtype=bool) if seen is None else seen
    return FlightModel(seen, scatter, XY_M, (CELL_M, CELL_M))


def view(cells):
    v = np.zeros(N)
    v[list(cells)] = 1.0
    return v


def test_spread_entropy_is_the_gaussian_width_of_the_filter_in_metres():
    one_cell = np.zeros((1, N))
    one_cell[0, 10] = 1.0
    halves = np.zeros((1, N))
    halves[0, [6, 14]] = 0.5  # 80 m apart: 40 m either side of the mean
    cell_var = CELL_M**2 / 12.0
    np.testing.assert_allclose(spread_entropy(one_cell, XY_M, (CELL_M, CELL_M)),
                               0.5 * np.log(cell_var**2))
    np.testing.assert_allclose(spread_entropy(halves, XY_M, (CELL_M, CELL_M)),
                               0.5 * np.log((40.0**2 + cell_var) * cell_var))


def test_a_view_over_a_found_target_costs_its_scatter_and_one_elsewhere_nothing():
    weights = np.zeros((1, N))
    weights[0, 10] = 1.0  # a target known to stand on cell 10
    views = np.stack([view(range(8, 13)), view(range(0, 3))])
    cost = flight_cost(weights, views, np.zeros((0, N)), model(), detect_prob=0.9)
    # seen, it runs to cell 7 or 13 whatever the outcome: 30 m either side
    width = 0.5 * np.log((30.0**2 + CELL_M**2 / 12) * CELL_M**2 / 12)
    stays = 0.5 * np.log((CELL_M**2 / 12) ** 2)
    np.testing.assert_allclose(cost[:, 0], [width - stays, 0.0], atol=1e-9)


def test_cells_already_seen_or_taken_by_an_earlier_scout_cost_nothing_again():
    weights = np.zeros((1, N))
    weights[0, 10] = 1.0
    views = view(range(8, 13))[None]
    seen = np.zeros(N, dtype=bool)
    seen[8:13] = True
    assert flight_cost(weights, views, np.zeros((0, N)), model(seen), 0.9)[0, 0] == 0.0
    assert flight_cost(weights, views, views, model(), 0.9)[0, 0] == 0.0
    # a wider view than the one taken sends the target farther: it costs the difference
    wider = view(range(6, 15))[None]
    assert flight_cost(weights, wider, views, model(), 0.9)[0, 0] > 0.0


def test_the_cost_is_expected_over_the_views_outcome():
    weights = np.zeros((1, N))
    weights[0, [10, 18]] = 0.5  # on cell 10 or on cell 18; the view sees 10 only
    p_d, p_f = 0.8, 1e-3
    v = view([10])
    cost = flight_cost(weights, v[None], np.zeros((0, N)), model(), p_d, p_f)[0, 0]
    m = model()
    expected = 0.0
    q = p_d * v + p_f * (1 - v)
    for likelihood in (q, 1 - q):
        post = weights * likelihood
        p_z = post.sum()
        post /= p_z
        moved = spread_entropy((scatter(v > 0.5).T @ post.T).T, m.cells_xy_m, m.cell_size_m)
        stay = spread_entropy(post, m.cells_xy_m, m.cell_size_m)
        expected += p_z * (moved - stay)[0]
    np.testing.assert_allclose(cost, expected)
    assert cost > 0


def test_the_hiding_rule_narrows_the_cells_but_widens_the_ground_after_a_view(small_city):
    """Why the cost measures width in metres: the real rule gathers a wide filter onto
    the unseen cells (its cell entropy falls) while it scatters a found target."""
    from activescout.targets.policies import ActiveHiding

    rng = np.random.default_rng(0)
    policy = ActiveHiding()
    cells = policy.reset(rng, small_city, 1)
    grid = small_city.grid
    m = FlightModel(np.zeros(grid.n_cells, dtype=bool), policy.transition, grid.centres_m,
                    grid.cell_size_m)
    found = np.zeros((1, grid.n_cells))
    found[0, cells[0]] = 1.0
    near = np.linalg.norm(grid.centres_m - grid.centres_m[cells[0]], axis=1) < 40.0
    cost = flight_cost(found, near[None].astype(float), np.zeros((0, grid.n_cells)), m, 0.9)
    assert cost[0, 0] > 1.0  # scattered to the edge of the seen disc, ~40 m
    wide = np.where(policy.walkable, 1.0, 0.0)[None] / policy.walkable.sum()
    moved = (policy.transition(near).T @ wide.T).T
    def cell_entropy(w):
        return -(w[w > 0] * np.log(w[w > 0])).sum()
    assert cell_entropy(moved) < cell_entropy(wide)
