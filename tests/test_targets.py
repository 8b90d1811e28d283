"""Target policies on the ground graph of a small box city."""

import numpy as np
import pytest
from scipy.sparse import csgraph

from activescout.maps.synthetic import box_city
from activescout.targets import TARGET_POLICIES, SeenBuffer, make_target_policy
from activescout.targets.policies import trace_path


@pytest.fixture(scope="module")
def city():
    return box_city([(-60, -60, -20, 60, 40), (40, -100, 100, -40, 30), (100, 100, 140, 140, 20)])


def run(city, name, seed, steps=60, seen=None, plan_every=30, **options):
    """``steps`` control steps, a planning step (``policy.plan``) every ``plan_every``."""
    rng = np.random.default_rng(seed)
    policy = make_target_policy(name, **options)
    cells = policy.reset(rng, city, 6)
    seen = np.zeros(city.grid.n_cells, bool) if seen is None else seen
    history = [cells]
    for step in range(steps):
        if step % plan_every == 0:
            policy.plan(cells, seen, rng)
        cells = policy.step(cells, seen, rng)
        history.append(cells)
    return policy, np.array(history)


def north_east_unseen(grid):
    return (grid.centres_m[:, 0] > 150) & (grid.centres_m[:, 1] > 150)


@pytest.mark.parametrize("name", list(TARGET_POLICIES))
def test_moves_are_single_edges_on_free_cells(city, name):
    # active targets hide near where they stand unless the scout has seen it
    seen = ~north_east_unseen(city.grid) if name == "active" else None
    _, hist = run(city, name, seed=3, seen=seen, plan_every=10)
    graph = city.graph.tocsr()
    free = city.grid.free
    assert len(set(hist[0])) == len(hist[0])  # distinct starts
    assert free[hist].all()
    old, new = hist[:-1].ravel(), hist[1:].ravel()
    moved = old != new
    if moved.any():
        assert np.all(np.asarray(graph[old[moved], new[moved]]).ravel() > 0)
    if name == "stationary":
        assert not moved.any()
    else:
        assert moved.mean() > 0.5


@pytest.mark.parametrize("name", list(TARGET_POLICIES))
def test_same_seed_same_walk(city, name):
    _, a = run(city, name, seed=11, steps=40)
    _, b = run(city, name, seed=11, steps=40)
    _, c = run(city, name, seed=12, steps=40)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_goal_targets_reach_their_goals(city):
    rng = np.random.default_rng(0)
    policy = make_target_policy("goal")
    cells = policy.reset(rng, city, 3)
    seen = np.zeros(city.grid.n_cells, bool)
    cells = policy.step(cells, seen, rng)
    goals = policy.goals.copy()
    hops = np.array([len(p) for p in policy.paths])
    dist_m = csgraph.dijkstra(city.graph, indices=cells)[np.arange(3), goals]
    path_m = [sum(city.graph[a, b] for a, b in zip([c, *p[:-1]], p, strict=True))
              for c, p in zip(cells, policy.paths, strict=True)]
    np.testing.assert_allclose(path_m, dist_m)  # shortest paths in metres
    for step in range(1, hops.max() + 2):
        cells = policy.step(cells, seen, rng)
        arriving = hops == step
        np.testing.assert_array_equal(cells[arriving], goals[arriving])
        left = hops == step - 1
        assert np.all(policy.goals[left] != goals[left])  # a new goal on arrival


@pytest.mark.parametrize("name", ["active", "evasive"])
def test_hiding_targets_head_to_unseen_cells(city, name):
    # The scout has seen everything except the north-east corner.
    unseen = north_east_unseen(city.grid)
    policy, hist = run(city, name, seed=5, steps=90, seen=~unseen)
    assert np.all(unseen[policy.goals])
    # 90 steps (three legs of at most 20 edges for "active") reach anywhere in 40 x 40
    assert unseen[hist[-1]].all()
    # Once hidden they stay hidden.
    arrived = np.argmax(unseen[hist], axis=0)
    for t, a in enumerate(arrived):
        assert unseen[hist[a:, t]].all()


def test_active_walks_at_most_20_edges_per_planning_step_then_waits(city):
    """The reference rule: one goal per planning step among the 20 unseen cells nearest
    by Euclidean distance, a shortest path cut at 20 edges walked one node per control
    step, then waiting for the rest of the planning step."""
    grid, graph = city.grid, city.graph.tocsr()
    seen = ~north_east_unseen(grid)
    rng = np.random.default_rng(7)
    policy = make_target_policy("active")
    cells = policy.reset(rng, city, 6)
    unseen_cells = np.flatnonzero(~seen & policy.walkable)
    walked_full_legs = 0
    for _ in range(4):  # planning steps of 30 control steps
        policy.plan(cells, seen, rng)
        d_m = np.linalg.norm(grid.centres_m[unseen_cells][None] - grid.centres_m[cells][:, None],
                             axis=-1)
        twentieth_m = np.sort(d_m, axis=1)[:, 19]
        goal_d_m = np.linalg.norm(grid.centres_m[policy.goals] - grid.centres_m[cells], axis=1)
        assert np.all(~seen[policy.goals]) and np.all(goal_d_m <= twentieth_m + 1e-9)
        _, pred = csgraph.dijkstra(graph, indices=cells, return_predecessors=True)
        path_edges = np.array([len(trace_path(pred[i], c, g))
                               for i, (c, g) in enumerate(zip(cells, policy.goals, strict=True))])
        leg = [cells]
        for _ in range(30):
            cells = policy.step(cells, seen, rng)
            leg.append(cells)
        leg = np.array(leg)
        moved = leg[1:] != leg[:-1]
        edges = moved.sum(axis=0)
        np.testing.assert_array_equal(edges, np.minimum(path_edges, 20))
        # every move is one edge, and once a target stops it waits out the leg
        assert np.all(np.asarray(graph[leg[:-1][moved], leg[1:][moved]]).ravel() > 0)
        for t in range(len(cells)):
            assert not moved[edges[t]:, t].any()
        reached = path_edges <= 20
        np.testing.assert_array_equal(cells[reached], policy.goals[reached])
        walked_full_legs += int((edges == 20).sum())
    assert walked_full_legs > 0  # the far targets did walk whole 20-edge legs


def _four_targets_with_everything_seen(city, name):
    """(rng, policy, its 4 start cells, a seen buffer with every cell marked)."""
    rng = np.random.default_rng(2)
    policy = make_target_policy(name)
    cells = policy.reset(rng, city, 4)
    buffer = SeenBuffer(city.grid.n_cells)
    buffer.mark(np.ones(city.grid.n_cells))
    return rng, policy, cells, buffer


def test_active_targets_stay_when_all_seen_and_move_after_a_reset(city):
    rng, policy, cells, buffer = _four_targets_with_everything_seen(city, "active")
    policy.plan(cells, buffer.mask, rng)
    for _ in range(5):
        np.testing.assert_array_equal(policy.step(cells, buffer.mask, rng), cells)
    buffer.reset()
    seen = ~north_east_unseen(city.grid)
    policy.plan(cells, seen, rng)
    assert np.any(policy.step(cells, seen, rng) != cells)


def test_evasive_targets_fall_back_and_retarget_after_a_reset(city):
    rng, policy, cells, buffer = _four_targets_with_everything_seen(city, "evasive")
    new = policy.step(cells, buffer.mask, rng)
    assert np.all(policy.goals == -1)  # nothing left to hide in: random walk
    assert np.any(new != cells)
    buffer.reset()
    assert buffer.fraction == 0.0
    policy.step(new, buffer.mask, rng)
    assert np.all(policy.goals >= 0)


def test_evasive_stay_when_all_seen(city):
    rng = np.random.default_rng(2)
    policy = make_target_policy("evasive", when_all_seen="stay")
    cells = policy.reset(rng, city, 4)
    np.testing.assert_array_equal(policy.step(cells, np.ones(city.grid.n_cells, bool), rng), cells)


def test_evasive_speed_is_edges_per_control_step(city):
    unseen = north_east_unseen(city.grid)
    _, slow = run(city, "evasive", seed=4, steps=6, seen=~unseen)
    _, fast = run(city, "evasive", seed=4, steps=6, seen=~unseen, edges_per_step=3)
    hops = csgraph.dijkstra(city.graph, unweighted=True)
    slow_hops = hops[slow[:-1].ravel(), slow[1:].ravel()]
    fast_hops = hops[fast[:-1].ravel(), fast[1:].ravel()]
    assert slow_hops.max() == 1 and fast_hops.max() == 3
    with pytest.raises(ValueError, match="edges_per_step"):
        make_target_policy("evasive", edges_per_step=0)


def test_seen_buffer_accumulates():
    buf = SeenBuffer(5)
    buf.mark(np.array([1, 0, 0, 0, 0], bool))
    buf.mark(np.array([0, 0, 0.3, 0, 0]))
    np.testing.assert_array_equal(buf.mask, [1, 0, 1, 0, 0])
    assert buf.fraction == pytest.approx(0.4)


def test_bad_inputs(city):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown target policy"):
        make_target_policy("teleport")
    policy = make_target_policy("random-walk")
    with pytest.raises(ValueError, match="fewer targets"):
        policy.reset(rng, city, 10_000)
    cells = policy.reset(rng, city, 2)
    with pytest.raises(ValueError, match="seen must have shape"):
        policy.step(cells, np.zeros(3, bool), rng)


def test_trace_path():
    _, pred = csgraph.dijkstra(city_graph_line(), indices=0, return_predecessors=True)
    assert trace_path(pred, 0, 3) == [1, 2, 3]
    assert trace_path(pred, 0, 0) == []


def city_graph_line():
    import scipy.sparse as sp

    return sp.csr_matrix(sp.diags([1.0, 1.0, 1.0], 1, shape=(4, 4)) + sp.diags([1.0] * 3, -1))


def test_active_transition_is_the_policys_own_move(city):
    """The transition a tracker that knows the rule predicts with: each row sums to 1,
    puts mass only where the policy's walk can end, and its mean end cell is where 400
    targets started in the same cell end: to half a cell for goals within reach; for a
    walk cut at 20 edges around a building to 5 cells (the straight-line cut stands
    where the shortest path does not go)."""
    grid = city.grid
    seen = ~north_east_unseen(grid)
    rng = np.random.default_rng(3)
    policy = make_target_policy("active")
    policy.reset(rng, city, 6)
    transition = policy.transition(seen)
    np.testing.assert_allclose(np.asarray(transition.sum(axis=1)).ravel(), 1.0)
    unseen = np.flatnonzero(~seen & policy.walkable)
    near = unseen[np.argmin(np.linalg.norm(grid.centres_m[unseen] - [160.0, 160.0], axis=1))]
    walkable = np.flatnonzero(policy.walkable)
    far = walkable[np.argmin(np.linalg.norm(grid.centres_m[walkable] - [-150.0, -150.0], axis=1))]
    cell_m = max(grid.cell_size_m)
    for start, tolerance_m in ((near, 0.5 * cell_m), (far, 5.0 * cell_m)):
        cells = np.full(400, start)
        policy.plan(cells, seen, rng)
        for _ in range(30):
            cells = policy.step(cells, seen, rng)
        row = transition[start].toarray().ravel()
        if start == near:  # uncut: every end is one of the 20 unseen goals
            assert set(np.flatnonzero(row)) >= set(cells) and not seen[np.flatnonzero(row)].any()
        else:  # cut after 20 edges: 20 grid steps from the start at most
            r0, c0 = divmod(start, grid.nx)
            r, c = np.divmod(np.flatnonzero(row), grid.nx)
            assert np.maximum(abs(r - r0), abs(c - c0)).max() <= 20
        predicted_m = row @ grid.centres_m
        walked_m = grid.centres_m[cells].mean(axis=0)
        print(f"start {start}: predicted mean {predicted_m.round(1)}, walked {walked_m.round(1)} m")
        assert np.linalg.norm(predicted_m - walked_m) < tolerance_m
    everything_seen = policy.transition(np.ones(grid.n_cells, bool))
    np.testing.assert_array_equal(everything_seen.toarray(), np.eye(grid.n_cells))  # all stay


def test_targets_start_on_the_walkable_cells_never_in_a_sealed_courtyard(courtyard_city):
    """``CityMap.walkable``: the free cells of the ground graph's largest component. The
    courtyard's 6 x 6 cells are free and sealed off by its walls; every start cell, over
    many draws, is walkable."""
    grid, walkable = courtyard_city.grid, courtyard_city.walkable
    sealed = grid.free & ~walkable
    centres = grid.centres_m[sealed][:, :2]
    assert sealed.sum() == 36 and centres.min() == 105.0 and centres.max() == 155.0
    policy = make_target_policy("stationary")
    starts = np.concatenate([policy.reset(np.random.default_rng(seed), courtyard_city, 50)
                             for seed in range(20)])
    assert walkable[starts].all()


def _argpartition_ties(first: str):
    """An np.argpartition that breaks ties by the lowest or the highest index: two
    stand-ins for numpy's CPU-specific selection kernels (a full stable sort is a valid
    partition for every kth)."""
    def argpartition(a, kth, axis=-1):
        if first == "low":
            return np.argsort(a, axis=axis, kind="stable")
        n = np.shape(a)[axis]
        return n - 1 - np.argsort(np.flip(a, axis), axis=axis, kind="stable")
    return argpartition


@pytest.mark.parametrize("name", ["active", "evasive"])
def test_hiding_targets_goals_do_not_depend_on_how_numpy_breaks_ties(city, name, monkeypatch):
    """The goal is drawn among the k nearest unseen cells; on a grid the k-th nearest
    is mostly a tie (with nothing seen, the 20th cell is on the ring of 8 at sqrt(5)
    cells). The set must not depend on the tie order of numpy's selection kernel, which
    differs between CPUs, or the same seed gives another run on another CPU."""
    seen = np.zeros(city.grid.n_cells, bool)
    real_argpartition = np.argpartition
    goals, sets = {}, {}
    for first in ("low", "high"):
        argpartition = _argpartition_ties(first)
        monkeypatch.setattr(np, "argpartition", argpartition)
        monkeypatch.setattr(np, "partition", lambda a, kth, axis=-1, f=argpartition:
                            np.take_along_axis(a, f(a, kth, axis), axis=axis))
        policy, hist = run(city, name, seed=11, steps=31, seen=seen)
        goals[first] = policy.goals.copy()
        d = np.linalg.norm(city.grid.centres_m[None] - city.grid.centres_m[hist[0]][:, None],
                           axis=-1)
        sets[first] = np.sort(argpartition(d, 19, axis=1)[:, :20], axis=1)
    monkeypatch.setattr(np, "argpartition", real_argpartition)
    assert (sets["low"] != sets["high"]).any(), "no tie at the 20th cell: the test tests nothing"
    np.testing.assert_array_equal(goals["low"], goals["high"])
