"""`SceneBelief`: what the scout knows of the scene, behind one interface.

The episode and the planner only talk to a belief, never to the simulator's ground
truth, so swapping the known map for an online NeRF changes nothing else:

- ``visible_cells_turn(poses)``: for each candidate pose, the visibility in [0, 1] of
  every filter cell over the full yaw turn the scout makes there;
- ``is_free(points)``: where the scout may plan to fly;
- ``scene_information(poses)``: the scene's predictive information terms per pose
  (``rgb``, ``depth``, ``occ``), zero when the scene is known;
- ``observe(rgb, depth_m, pose)`` and ``update()``: learn from the scout's own images
  (a no-op for the known map; the NeRF trains in ``update``), whose metrics are
  ``metric_names``.

:func:`activescout.belief.factory.make_belief` builds the one an episode config asks for.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

SCENE_TERMS = ("rgb", "depth", "occ")


class SceneBelief(ABC):
    name: str = "belief"
    #: Whether :meth:`observe` learns from the scout's images; a run that neither
    #: learns from them nor records them renders none.
    needs_images: bool = False
    #: Names of the metrics :meth:`update` returns (the ``belief_*`` columns of
    #: metrics.csv).
    metric_names: tuple[str, ...] = ()

    @abstractmethod
    def visible_cells_turn(self, poses: np.ndarray) -> np.ndarray:
        """(n, 5) poses -> (n, N) visibility of the filter cells over a full yaw turn."""

    @abstractmethod
    def is_free(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 3) points -> (...) bool: may the scout be there."""

    def scene_information(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """(n, 5) poses -> {term: (n,)} predictive information about the scene (nats)."""
        zeros = np.zeros(len(poses))
        return {term: zeros for term in SCENE_TERMS}

    def observe(self, rgb: np.ndarray, depth_m: np.ndarray, pose: np.ndarray) -> None:
        """Take in one image the scout saw (a known map has nothing to learn)."""
        return None

    def update(self) -> dict[str, float]:
        """Between planning steps: learn from what was observed. Returns metrics."""
        return {}

    def snapshot(self, pose: np.ndarray) -> dict[str, np.ndarray]:
        """What the belief shows of the scene, for the recording: e.g. ``rgb`` and
        ``depth_m`` rendered at ``pose``, ``occupied_m`` points. Empty for the known map."""
        return {}

    def save(self, folder, prefix: str = "") -> None:
        """Write the learned state (a checkpoint) into the run folder, its file name
        starting with ``prefix``; nothing to save for the known map."""
        return None
