"""Ground-target policies: how the targets walk the city's ground graph.

Targets live on graph nodes (= filter-grid cells, see :mod:`activescout.maps.grid`)
and move at most one graph edge per control step (``evasive``: a set number). A policy
is stateful (paths, goals) and is driven by the episode:

    policy = TARGET_POLICIES["active"]()
    cells = policy.reset(rng, city, n_targets)      # (m,) start cells
    for each planning step (the survey counts as one):
        policy.plan(cells, seen, rng)               # decisions made once per leg
        for each control step of it:
            cells = policy.step(cells, seen, rng)   # seen: (N,) cells the scout has seen

``seen`` matters only to ``active`` and ``evasive`` targets; the episode owns the seen
buffer (see :class:`SeenBuffer`) and its resets.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from activescout.selection import k_smallest

if TYPE_CHECKING:  # for annotations only: maps.city imports trimesh
    from activescout.maps.city import CityMap


class TargetPolicy:
    """Base class. An implementation provides :meth:`_move` (and may extend
    :meth:`reset` to set up its state); the base class picks start cells and checks
    that moves stay on the graph."""

    name = "base"

    def reset(self, rng: np.random.Generator, city: CityMap, n_targets: int) -> np.ndarray:
        """Distinct start cells, uniform over the city's walkable cells
        (:attr:`~activescout.maps.city.CityMap.walkable`). Returns (m,) int cell indices."""
        if n_targets < 0:
            raise ValueError(f"n_targets must be >= 0, got {n_targets}")
        self.graph: sp.csr_matrix = city.graph.tocsr()
        self.n_cells = city.grid.n_cells
        self.walkable = city.walkable
        nodes = np.flatnonzero(self.walkable)
        if n_targets > len(nodes):
            raise ValueError(
                f"{n_targets} targets do not fit on {len(nodes)} walkable cells; use fewer targets"
            )
        return rng.choice(nodes, size=n_targets, replace=False)

    def plan(self, cells: np.ndarray, seen: np.ndarray, rng: np.random.Generator) -> None:
        """Called once at the start of every planning step (and of the survey), before its
        control steps; policies that decide per control step ignore it."""
        self._plan(np.asarray(cells, dtype=int), self._check_seen(seen), rng)

    def step(self, cells: np.ndarray, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One control step: move every target along the graph. ``cells`` (m,) int,
        ``seen`` (N,) bool; returns the new (m,) cells."""
        cells = np.asarray(cells, dtype=int)
        return np.asarray(self._move(cells, self._check_seen(seen), rng), dtype=int)

    def _check_seen(self, seen: np.ndarray) -> np.ndarray:
        seen = np.asarray(seen, dtype=bool)
        if seen.shape != (self.n_cells,):
            raise ValueError(f"seen must have shape ({self.n_cells},), got {seen.shape}")
        return seen

    def _plan(self, cells: np.ndarray, seen: np.ndarray, rng: np.random.Generator) -> None:
        return None

    def _move(self, cells: np.ndarray, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError


class Stationary(TargetPolicy):
    """Targets never move (the paper's exploration experiment)."""

    name = "stationary"

    def _move(self, cells, seen, rng):
        return cells.copy()


class RandomWalk(TargetPolicy):
    """Each step every target moves to a uniformly random graph neighbour."""

    name = "random-walk"

    def _move(self, cells, seen, rng):
        return random_neighbours(self.graph, cells, rng)


class _PathFollower(TargetPolicy):
    """Targets that follow a stored path to a goal, one node per step; subclasses say
    when to pick a new goal and which."""

    def reset(self, rng, city, n_targets):
        cells = super().reset(rng, city, n_targets)
        self.goals = np.full(n_targets, -1)
        self.paths: list[list[int]] = [[] for _ in range(n_targets)]
        return cells

    def _move(self, cells, seen, rng):
        stale = self._needs_goal(cells, seen)
        if stale.any():
            idx = np.flatnonzero(stale)
            # One Dijkstra from all re-planning targets at once.
            dist, pred = csgraph.dijkstra(self.graph, indices=cells[idx], return_predecessors=True)
            dist, pred = np.atleast_2d(dist), np.atleast_2d(pred)
            for row, i in enumerate(idx):
                goal = self._pick_goal(dist[row], seen, rng)
                self.goals[i] = goal
                self.paths[i] = trace_path(pred[row], cells[i], goal) if goal >= 0 else []
        new = cells.copy()
        for i, path in enumerate(self.paths):
            if path:
                new[i] = path.pop(0)
            elif self.goals[i] < 0:  # no goal reachable
                new[i] = self._fallback(cells[i : i + 1], rng)[0]
        return new

    def _needs_goal(self, cells, seen) -> np.ndarray:
        raise NotImplementedError

    def _pick_goal(self, dist: np.ndarray, seen: np.ndarray, rng) -> int:
        """A goal node from the (N,) graph distances of one target, or -1 for none."""
        raise NotImplementedError

    def _fallback(self, cells, rng):
        return cells.copy()


class GoalSeeking(_PathFollower):
    """Shortest path (Dijkstra) to a random walkable goal; a new goal on arrival."""

    name = "goal"

    def _needs_goal(self, cells, seen):
        return (self.goals < 0) | (cells == self.goals)

    def _pick_goal(self, dist, seen, rng):
        reachable = np.flatnonzero(np.isfinite(dist) & (dist > 0))
        return int(rng.choice(reachable)) if len(reachable) else -1


class ActiveHiding(TargetPolicy):
    """Targets that hide from the scout: the paper's "active" policy, as its reference
    code plays it (``scripts/target.py``, ``pipeline.py: rollout``).

    Once per planning step (:meth:`plan`) each target draws a goal uniformly among the
    ``k_nearest`` walkable cells nearest to it by Euclidean distance that the scout has
    not seen (its own cell counts, at distance 0), takes the shortest path there on the
    8-connected ground graph, cut after ``max_edges`` edges, and walks it one node per
    control step; then it waits where it is for the rest of the planning step. It reacts
    to the scout's views only at the next planning step. With nothing unseen left it
    stays. Goals are drawn among walkable cells (the component targets live in), so a
    goal is always reachable; the reference draws among all free cells and stays put
    when the goal is a sealed courtyard.
    """

    name = "active"

    def __init__(self, k_nearest: int = 20, max_edges: int = 20) -> None:
        if k_nearest < 1 or max_edges < 1:
            raise ValueError(
                f"k_nearest and max_edges must be >= 1, got {k_nearest} and {max_edges}"
            )
        self.k_nearest = k_nearest
        self.max_edges = max_edges

    def reset(self, rng, city, n_targets):
        cells = super().reset(rng, city, n_targets)
        self.centres_m = city.grid.centres_m
        self.grid_shape = city.grid.shape
        # the walkable cell nearest to every cell (itself if walkable), where a cut walk
        # of :meth:`transition` is snapped to
        rows, cols = ndimage.distance_transform_edt(
            ~self.walkable.reshape(self.grid_shape), return_distances=False,
            return_indices=True)
        self.nearest_walkable = (rows * self.grid_shape[1] + cols).ravel()
        self.goals = cells.copy()
        self.paths: list[list[int]] = [[] for _ in range(n_targets)]
        return cells

    def transition(self, seen: np.ndarray) -> sp.csr_matrix:
        """(N, N) sparse: the probability that a target in cell s stands in cell d at the
        end of the planning step that :meth:`plan` starts with this ``seen``, the policy's
        own move for a tracker that knows it (``hiding_model``; docs/design.md, "Target
        belief"). Its goal is uniform over the ``k_nearest`` unseen walkable cells nearest
        to s; a goal more than ``max_edges`` cells away (in the 8-connected grid's steps,
        the length of the shortest path over open ground) is cut there on the straight
        line, snapped to the nearest walkable cell. A path around a building is longer, so
        a cut move stands a little too far along. Cells off the walkable component stay."""
        seen = self._check_seen(seen)
        unseen = np.flatnonzero(self.walkable & ~seen)
        if not len(unseen):
            return sp.identity(self.n_cells, format="csr")
        sources = np.flatnonzero(self.walkable)
        k = min(self.k_nearest, len(unseen))
        _, nearest = cKDTree(self.centres_m[unseen]).query(self.centres_m[sources], k=k)
        goals = unseen[np.reshape(nearest, (len(sources), k))]
        ends = self._cut(np.repeat(sources, k), goals.ravel())
        stay = np.flatnonzero(~self.walkable)
        rows = np.concatenate([np.repeat(sources, k), stay])
        cols = np.concatenate([ends, stay])
        probs = np.concatenate([np.full(len(ends), 1.0 / k), np.ones(len(stay))])
        return sp.csr_matrix((probs, (rows, cols)), shape=(self.n_cells, self.n_cells))

    def _cut(self, sources: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The cell where a walk from each source towards its goal stands after at most
        ``max_edges`` steps of the 8-connected grid."""
        nx = self.grid_shape[1]
        (r0, c0), (r1, c1) = np.divmod(sources, nx), np.divmod(goals, nx)
        steps = np.maximum(np.abs(r1 - r0), np.abs(c1 - c0))
        frac = np.minimum(1.0, self.max_edges / np.maximum(steps, 1))
        cells = (np.rint(r0 + frac * (r1 - r0)).astype(int) * nx
                 + np.rint(c0 + frac * (c1 - c0)).astype(int))
        return np.where(steps <= self.max_edges, goals, self.nearest_walkable[cells])

    def _plan(self, cells, seen, rng):
        unseen = np.flatnonzero(self.walkable & ~seen)
        self.goals = cells.copy()
        self.paths = [[] for _ in cells]
        if not len(unseen) or not len(cells):
            return
        # (m, U) distances from every target to every unseen cell, in one expression.
        d_m = np.linalg.norm(self.centres_m[unseen][None] - self.centres_m[cells][:, None], axis=-1)
        k = min(self.k_nearest, len(unseen))
        nearest = k_smallest(d_m, k)  # (m, k): the same cells on every CPU
        pick = nearest[np.arange(len(cells)), rng.integers(0, k, size=len(cells))]
        self.goals = unseen[pick]
        _, pred = csgraph.dijkstra(self.graph, indices=cells, return_predecessors=True)
        pred = np.atleast_2d(pred)
        for i, (cell, goal) in enumerate(zip(cells, self.goals, strict=True)):
            self.paths[i] = trace_path(pred[i], cell, goal)[: self.max_edges]

    def _move(self, cells, seen, rng):
        new = cells.copy()
        for i, path in enumerate(self.paths):
            if path:
                new[i] = path.pop(0)
        return new


class EvasiveHiding(_PathFollower):
    """Targets that hide from the scout continuously (a harder game than the paper's).

    Each control step every target walks ``edges_per_step`` graph edges by Dijkstra to
    a node the scout has not seen, chosen uniformly among the ``k_nearest`` unseen nodes
    by graph distance (its own node counts, so a target on unseen ground tends to stay
    near it). It re-chooses when it reaches its goal or the goal becomes seen, so it
    reacts to the scout's views at once. When every reachable node is seen it
    random-walks (``when_all_seen="random-walk"``) or stays (``"stay"``).
    """

    name = "evasive"

    def __init__(self, k_nearest: int = 10, when_all_seen: str = "random-walk",
                 edges_per_step: int = 1) -> None:
        if k_nearest < 1:
            raise ValueError(f"k_nearest must be >= 1, got {k_nearest}")
        if edges_per_step < 1:
            raise ValueError(f"edges_per_step must be >= 1, got {edges_per_step}")
        if when_all_seen not in ("random-walk", "stay"):
            raise ValueError(
                f"when_all_seen must be 'random-walk' or 'stay', got {when_all_seen!r}"
            )
        self.k_nearest = k_nearest
        self.when_all_seen = when_all_seen
        self.edges_per_step = edges_per_step

    def _move(self, cells, seen, rng):
        for _ in range(self.edges_per_step):
            cells = super()._move(cells, seen, rng)
        return cells

    def _needs_goal(self, cells, seen):
        has_goal = self.goals >= 0
        goal_seen = np.zeros_like(has_goal)
        goal_seen[has_goal] = seen[self.goals[has_goal]]
        # Targets without a goal (all seen) retry every step: a reset of the seen buffer
        # or a move of the scout may have opened new hiding places.
        return ~has_goal | (cells == self.goals) | goal_seen

    def _pick_goal(self, dist, seen, rng):
        candidates = np.flatnonzero(np.isfinite(dist) & ~seen)
        if not len(candidates):
            return -1
        k = min(self.k_nearest, len(candidates))
        nearest = candidates[k_smallest(dist[candidates][None], k)[0]]
        return int(rng.choice(nearest))

    def _fallback(self, cells, rng):
        if self.when_all_seen == "stay":
            return cells.copy()
        return random_neighbours(self.graph, cells, rng)


# --- graph helpers -------------------------------------------------------------------------


def random_neighbours(graph: sp.csr_matrix, cells: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
    """(m,) a uniformly random neighbour of each cell (the cell itself if it has none)."""
    start = graph.indptr[cells]
    degree = graph.indptr[cells + 1] - start
    pick = start + np.floor(rng.random(len(cells)) * degree).astype(int)
    return np.where(degree > 0, graph.indices[np.minimum(pick, graph.nnz - 1)], cells)


def trace_path(predecessors: np.ndarray, source: int, goal: int) -> list[int]:
    """Nodes from ``source`` (excluded) to ``goal`` (included) along a Dijkstra
    predecessor row rooted at ``source``."""
    path = []
    node = int(goal)
    while node != source and node >= 0:
        path.append(node)
        node = int(predecessors[node])
    if node != source:
        raise ValueError(f"goal {goal} is not reachable from {source}")
    return path[::-1]


class SeenBuffer:
    """Cells the scout has seen since the last reset (what active targets avoid).

    The episode marks each control step's visible cells and calls :meth:`reset` every
    10 planning steps (the paper; ``EpisodeConfig.seen_reset`` says when exactly), so
    targets may return to old hiding places."""

    def __init__(self, n_cells: int) -> None:
        self._mask = np.zeros(n_cells, dtype=bool)

    @property
    def mask(self) -> np.ndarray:
        """(N,) bool, a copy."""
        return self._mask.copy()

    def mark(self, mask: np.ndarray) -> None:
        """Add the cells where ``mask`` (N,) is true (or > 0 for a soft visibility)."""
        self._mask |= np.asarray(mask) > 0

    def reset(self) -> None:
        self._mask[:] = False

    @property
    def fraction(self) -> float:
        return float(self._mask.mean())


#: Target policies by CLI name.
TARGET_POLICIES: dict[str, type[TargetPolicy]] = {
    cls.name: cls for cls in (Stationary, RandomWalk, GoalSeeking, ActiveHiding, EvasiveHiding)
}


def make_target_policy(name: str, **options) -> TargetPolicy:
    try:
        cls = TARGET_POLICIES[name]
    except KeyError:
        raise ValueError(
            f"unknown target policy {name!r}; choose one of {', '.join(TARGET_POLICIES)}"
        ) from None
    return cls(**options)
