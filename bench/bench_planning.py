"""Time the components of one planning step (and one control step's filter and targets).

    python bench/bench_planning.py [--map philly_cc] [--candidates 100] [--filters 5]

Each vectorised component is timed against a simple baseline in the same run:

* detection MI over C candidates x F filters x N cells (philly_cc: N = 8000) against
  a loop over (candidate, filter) pairs with numpy over cells, and against a pure
  Python loop over cells (timed on one pair, scaled to C x F);
* expected detections (the MAP objective), same shapes;
* the filter bank's predict + update for F filters against a loop over filters;
* candidate sampling (10 waypoints x 10 particles), trajectory planning (random
  pairs of waypoints), and one control step of 4 active targets.

Prints median times in milliseconds and the speed-up ratios.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from scipy import signal

from activescout.maps import load_city
from activescout.planning import (
    detection_information,
    expected_detections,
    plan_trajectory,
    sample_candidates,
)
from activescout.targets import make_target_policy
from activescout.tracking import GridBayesFilter, corner_ring_kernel


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in seconds (the machine is shared, so single runs
    are noisy; medians of both sides of a ratio are compared)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def h(p):
    return 0.0 if p <= 0.0 or p >= 1.0 else -p * math.log(p) - (1 - p) * math.log(1 - p)


def mi_loop(weights, vis, p_d, p_f):
    """Baseline: one (candidate, filter) pair at a time, numpy over cells."""
    out = np.empty((len(vis), len(weights)))
    for c, v in enumerate(vis):
        q = p_f + (p_d - p_f) * v
        hq = -(q * np.log(q) + (1 - q) * np.log1p(-q))
        for f, w in enumerate(weights):
            p = float(w @ q)
            out[c, f] = h(p) - float(w @ hq)
    return out


def mi_python(w, v, p_d, p_f):
    """Baseline: pure Python over cells, one (candidate, filter) pair."""
    p = 0.0
    eh = 0.0
    for wc, vc in zip(w.tolist(), v.tolist(), strict=True):
        q = p_d * vc + p_f * (1 - vc)
        p += wc * q
        eh += wc * h(q)
    return h(p) - eh


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--map", default="philly_cc")
    parser.add_argument("--candidates", type=int, default=100)
    parser.add_argument("--filters", type=int, default=5)
    parser.add_argument("--pairs", type=int, default=20)
    args = parser.parse_args()

    city = load_city(args.map)
    grid = city.grid
    rng = np.random.default_rng(0)
    n_c, n_f, n = args.candidates, args.filters, grid.n_cells
    print(f"map {args.map}: {n} cells ({grid.free.sum()} free); "
          f"{n_c} candidates x {n_f} filters")

    # Realistic inputs: filters that have been through a few steps, blocky visibility.
    bank = GridBayesFilter(grid, n_f, corner_ring_kernel())
    for _ in range(5):
        bank.predict()
        bank.update(rng.random(n) < 0.2, {0: grid.centres_m[int(rng.integers(n))]})
    weights = np.array(bank.weights)
    vis = (rng.random((n_c, n)) < 0.15).astype(float)

    print("\n-- objectives")
    fast = detection_information(weights, vis, 0.95, 1e-3)
    slow = mi_loop(weights, vis, 0.95, 1e-3)
    assert np.allclose(fast, slow, atol=1e-12)
    assert abs(mi_python(weights[1], vis[3], 0.95, 1e-3) - fast[3, 1]) < 1e-9
    t_fast = timed(lambda: detection_information(weights, vis, 0.95, 1e-3), 20)
    t_loop = timed(lambda: mi_loop(weights, vis, 0.95, 1e-3), 10)
    t_py = timed(lambda: mi_python(weights[1], vis[3], 0.95, 1e-3), 3) * n_c * n_f
    t_map = timed(lambda: expected_detections(weights, vis, 0.95), 20)
    print(f"detection MI, matrix products : {1e3 * t_fast:9.2f} ms")
    print(f"detection MI, loop over pairs : {1e3 * t_loop:9.2f} ms  ({t_loop / t_fast:6.1f}x)")
    print(f"detection MI, Python per cell : {1e3 * t_py:9.0f} ms  ({t_py / t_fast:6.0f}x, "
          f"one pair timed, scaled by {n_c * n_f})")
    print(f"expected detections (MAP)     : {1e3 * t_map:9.2f} ms")

    print("\n-- filter bank, one control step")
    ny, nx = grid.shape
    kernel = corner_ring_kernel()
    detections = {0: grid.centres_m[int(np.flatnonzero(grid.free)[0])]}
    one_vis = vis[0]

    def bank_step():
        bank.predict()
        bank.update(one_vis, detections)

    free = grid.free.astype(float)

    def loop_step():
        for f in range(n_f):
            w = signal.convolve2d(weights[f].reshape(ny, nx), kernel, mode="same").ravel() * free
            w /= w.sum()
            w *= 1 - 0.95 * one_vis
            w /= w.sum()

    t_bank = timed(bank_step, 20)
    t_loop = timed(loop_step, 20)
    print(f"predict + update, bank        : {1e3 * t_bank:9.2f} ms")
    print(f"predict + update, loop        : {1e3 * t_loop:9.2f} ms  ({t_loop / t_bank:6.1f}x)")

    print("\n-- candidates, trajectories, targets")
    scene = city.scene
    bounds = (scene.grid_x_m, scene.grid_y_m)
    t_cand = timed(lambda: sample_candidates(rng, city, bounds, scene.waypoint_altitude_m), 10)
    print(f"sample 10 x 10 candidates     : {1e3 * t_cand:9.2f} ms")
    ends = sample_candidates(rng, city, bounds, scene.waypoint_altitude_m,
                             n_waypoints=args.pairs + 1, n_particles=1)[:, 0]
    plan_trajectory(ends[0], ends[1], city)  # imports rotorpy / cvxopt once
    times, methods = [], []
    for a, b in zip(ends[:-1], ends[1:], strict=True):
        t0 = time.perf_counter()
        traj = plan_trajectory(a, b, city, rng=rng)
        times.append(time.perf_counter() - t0)
        methods.append(traj.method)
    share = {m: methods.count(m) for m in sorted(set(methods))}
    print(f"plan_trajectory, {args.pairs} pairs    : {1e3 * statistics.median(times):9.2f} ms "
          f"median, {1e3 * max(times):.0f} ms max; methods {share}")
    policy = make_target_policy("active")
    cells = policy.reset(rng, city, 4)
    seen = rng.random(n) < 0.5
    steps = 120
    t0 = time.perf_counter()
    for i in range(steps):
        if i % 30 == 0:
            seen = rng.random(n) < 0.5  # a planning step: new views, the targets re-plan
            policy.plan(cells, seen, rng)
        cells = policy.step(cells, seen, rng)
    t_targets = (time.perf_counter() - t0) / steps
    print(f"4 active targets, one step    : {1e3 * t_targets:9.2f} ms (mean of {steps})")


if __name__ == "__main__":
    main()
