"""The simulator: a `CityMap` and its targets in a headless pyrender scene.

`World` renders RGB-D views, detects targets and tells which filter cells a view sees.
Importing this package sets ``PYOPENGL_PLATFORM`` (EGL, else OSMesa) before pyrender
is imported; see `headless.py`.
"""

from activescout.camera import SKY_DEPTH_M
from activescout.sim.headless import HeadlessGLError
from activescout.sim.shading import TARGET_COLOURS, Sun
from activescout.sim.visibility import DEFAULT_TOLERANCE_M, visible_in_depth
from activescout.sim.world import VISIBILITY_PX, Detection, InvalidPoseError, World

__all__ = [
    "DEFAULT_TOLERANCE_M",
    "SKY_DEPTH_M",
    "TARGET_COLOURS",
    "VISIBILITY_PX",
    "Detection",
    "HeadlessGLError",
    "InvalidPoseError",
    "Sun",
    "World",
    "visible_in_depth",
]
