"""`GroundTruthMap`: the scout knows the city mesh (the paper's "GTmap" policies)."""

from __future__ import annotations

import numpy as np

from activescout.belief.base import SceneBelief
from activescout.camera import Intrinsics

CLEARANCE_M = 5.0  # keep planned flight this far above rooftops and the ground


class GroundTruthMap(SceneBelief):
    name = "gt"

    def __init__(self, world, visibility_intrinsics: Intrinsics, n_yaws: int = 4,
                 sees: str = "point") -> None:
        self.world = world
        self.visibility_intrinsics = visibility_intrinsics
        self.n_yaws = n_yaws
        #: "point": a cell is seen when its 1 px point is; "sprite": when a target's
        #: sprite there would be detectable (sensing.FILTER_SEES)
        self.sees = sees

    def visible_cells_turn(self, poses: np.ndarray) -> np.ndarray:
        # by the world's visibility method: the height field unless told "render"
        if self.sees == "sprite":
            return self.world.sprite_cells(poses, n_yaws=self.n_yaws).astype(np.float64)
        visible = self.world.visible_cells_turn(
            poses,
            n_yaws=self.n_yaws,
            intrinsics=self.visibility_intrinsics,
            max_range_m=self.world.seen_range_m,
        )
        return visible.astype(np.float64)

    def is_free(self, points_m: np.ndarray) -> np.ndarray:
        return self.world.city.is_free(points_m, clearance_m=CLEARANCE_M)
