"""`SceneBelief`: what the scout knows of the scene, behind one interface.

The episode and the planner only talk to a belief, never to the simulator's ground
truth, so swapping the known map for an online NeRF changes nothing else:

- ``visible_cells_turn(poses)``: for each candidate pose, the visibility in [0, 1] of
  every filter cell over the full yaw turn the scout makes there;
- ``is_free(points)`` / ``segment_free(a, b)``: where the scout may plan to fly;
- ``scene_information(poses)``: the scene's predictive information terms per pose
  (``rgb``, ``depth``, ``occ``), zero when the scene is known;
- ``observe(rgb, depth_m, pose)`` and ``update()``: learn from the scout's own images
  (a no-op for the known map; the NeRF trains in ``update``).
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

    @abstractmethod
    def visible_cells_turn(self, poses: np.ndarray) -> np.ndarray:
        """(n, 5) poses -> (n, N) visibility of the filter cells over a full yaw turn."""

    @abstractmethod
    def is_free(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 3) points -> (...) bool: may the scout be there."""

    @abstractmethod
    def segment_free(self, start_m: np.ndarray, end_m: np.ndarray) -> np.ndarray:
        """(..., 3) start and end points -> (...) bool: may the scout fly straight between."""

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

    def save(self, folder) -> None:
        """Write the learned state (a checkpoint) into the run folder; nothing to save for
        the known map."""
        return None
