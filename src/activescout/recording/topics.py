"""Topic names of a run's MCAP log, which are also the entity paths of the live Rerun view.

The MCAP importer of Rerun turns each topic into the entity of the same path, so the
recorded run and the live stream share one blueprint (report/rerun_view.py).
"""

#: The scout's camera: ``{SCOUT_CAMERA}/rgb``, ``/depth``, ``/calibration``.
SCOUT_CAMERA = "/scout/camera"
CAMERA_RGB = f"{SCOUT_CAMERA}/rgb"
CAMERA_DEPTH = f"{SCOUT_CAMERA}/depth"
CAMERA_CALIBRATION = f"{SCOUT_CAMERA}/calibration"
TF = "/tf"  # world -> camera
SCOUT_POSE = "/scout/pose"

TARGETS_TRUE = "/targets/true"
TARGETS_ESTIMATE = "/targets/estimate"
FILTERS = "/tracking/filters"
VISIBLE_CELLS = "/tracking/visible_cells"

CANDIDATES = "/planner/candidates"
GOAL = "/planner/goal"
TRAJECTORY = "/planner/trajectory"

#: The belief's view of the scene: the NeRF's render at the scout's pose, its solid voxels.
NERF_CAMERA = "/nerf"
NERF_RGB = f"{NERF_CAMERA}/rgb"
NERF_DEPTH = f"{NERF_CAMERA}/depth"
NERF_OCCUPIED = f"{NERF_CAMERA}/occupied"

LOG = "/log"  # warnings and notes


def extra_scout(k: int, name: str) -> str:
    """Topic ``name`` of scout ``k`` >= 1 of a run with several (``/scout_1/pose``); scout
    0 keeps the topics above, so a one-scout run's log is the same with or without it."""
    if k < 1:
        raise ValueError(f"scout 0 has the plain topics; extra scouts are 1, 2, ..., got {k}")
    return f"/scout_{k}/{name}"


def scout_camera(k: int) -> str:
    """The camera prefix of scout ``k``: :data:`SCOUT_CAMERA` for scout 0, else
    ``/scout_k/camera`` (its ``/rgb`` and ``/depth``)."""
    return SCOUT_CAMERA if k == 0 else extra_scout(k, "camera")


#: Of every extra scout: its pose (PoseInFrame) and camera images (when the run records
#: images; no calibration or frame of its own: ``/tf`` is scout 0's) every control step,
#: its goal and trajectory (point clouds) every planning step.
EXTRA_SCOUT_STEP = ("pose", "camera/rgb", "camera/depth")
EXTRA_SCOUT_PLAN = ("goal", "trajectory")

#: Written every control step, in this order.
STEP_TOPICS = (CAMERA_RGB, CAMERA_DEPTH, CAMERA_CALIBRATION, TF, SCOUT_POSE, TARGETS_TRUE,
               TARGETS_ESTIMATE, FILTERS, VISIBLE_CELLS)
#: Written every planning step.
PLAN_TOPICS = (CANDIDATES, GOAL, TRAJECTORY)
