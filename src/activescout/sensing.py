"""How far and by what rule the scout's camera detects targets and sees cells.

(A module of its own, outside :mod:`activescout.sim`, so that the config can check
these names without loading the renderer.)

Detection rules of ``World.detect`` (:data:`DETECT_RULES`):

* ``sprite`` (default, the paper's reference code): the target is a screen-space point
  drawn as the reference draws it, a :data:`SPRITE_PX` (8) px square point sprite at the
  target's depth, and it is detectable when any fragment of the sprite survives the
  depth test. So a target whose centre is just hidden is still detected when a corner of
  the sprite clears a roof line or a corner, within 4 px (12 m at 600 m). From random
  poses that makes a target detectable about 1.4x as often as its centre alone
  (docs/results.md, "Sensing: the sprite"). The cells the filters count as seen stay
  1-px points by default, as in the reference, so the filters' likelihood is
  conservative: a seen cell's target is always detectable, and a detection from just
  outside the seen cells is a bonus it does not expect (``filter_sees = "sprite"`` gives
  the miss update the sprite's own cells, :data:`FILTER_SEES`).
* ``point``: the target is the sprite's centre alone. It is detectable when its centre
  is within the detection range, projects into the image and is not behind a building at
  its pixel: the test that ``World.visible_cells`` applies to cell centres, exactly what
  the filters' likelihood assumes. An 8 m target at 1000 m spans 1.3 px of a 320 px,
  90 deg image, so neither point rule asks for a pixel count.
* ``pixels`` (physical): at least ``MIN_TARGET_PIXELS`` (4) pixels of the target's box
  survive the depth test of a segmentation pass, which limits the range to
  :func:`~activescout.sim.visibility.detection_range_m` (640 m for an 8 m box at 320 px).

Ranges: ``detect_range_m`` (default :data:`DEFAULT_RANGE_M`, the reference's far plane)
ends detections under every rule; cells count as seen up to ``seen_range_m``, by default
the detection range (:func:`sensing_ranges_m`).
"""

from __future__ import annotations

from activescout.camera import Intrinsics

DETECT_RULES = ("point", "sprite", "pixels")
#: Which cells the filters' miss update counts as seen (``EpisodeConfig.filter_sees``):
#: ``point``, the cells whose 1 px point is in sight (the reference's, and the cells the
#: targets hide from); ``sprite``, the cells where a target's sprite would be detectable,
#: the ``sprite`` rule's own likelihood. The same names say which cells the planner
#: scores as seen (``EpisodeConfig.planner_sees``).
FILTER_SEES = ("point", "sprite")
DEFAULT_DETECT_RULE = "sprite"
DEFAULT_RANGE_M = 1000.0
#: Side of the ``sprite`` rule's point sprite, pixels of the sensor image (the reference's
#: ``target_size``, drawn with ``ctx.point_size`` at 320 x 320 px).
SPRITE_PX = 8
#: How the filter cells a view sees are decided (``EpisodeConfig.visibility``): line of
#: sight over a height field (the city's raster in the simulator; the NeRF belief's
#: observed surfaces collapsed to columns), or the references: depth renders of the
#: city mesh (``World``), the voxel march through the NeRF's surface grid (``NerfBelief``).
VISIBILITY_METHODS = ("heightfield", "render")
DEFAULT_VISIBILITY = "heightfield"
#: What hides a cell from the NeRF scout's line of sight (belief/nerf.py says why closed
#: is the default): its observed surfaces closed by one voxel, or grown by one
NERF_OCCLUDERS = ("closed", "dilated")
#: Whether the NeRF scout's ground hides cells: ``observed``, its voxels hide as any
#: surface's do (a ground column tops out at its voxel's top, which may stand above the
#: targets); ``known``, the ground plane z = 0 that the free space assumes is known, so
#: a column with nothing solid above the ground layer hides nothing
NERF_GROUNDS = ("observed", "known")


def sensing_ranges_m(
    detect_rule: str,
    detect_range_m: float,
    seen_range_m: float,
    intrinsics: Intrinsics,
    target_size_m: float,
) -> tuple[float, float]:
    """``(detection range, seen range)`` in metres for a detection rule.

    The ``point`` and ``sprite`` rules detect up to ``detect_range_m``; the ``pixels``
    rule also stops where a target covers fewer than ``MIN_TARGET_PIXELS`` (4) pixels.
    ``seen_range_m`` 0 means "the detection range": beyond it a cell in plain view is not
    seen for tracking, because a target standing there could not be detected, and
    counting it as seen would let the filters drain mass from where targets can be."""
    if detect_rule not in DETECT_RULES:
        raise ValueError(
            f"unknown detection rule {detect_rule!r}; choose one of {', '.join(DETECT_RULES)}"
        )
    if detect_range_m <= 0 or seen_range_m < 0:
        raise ValueError("detect_range_m must be positive and seen_range_m non-negative")
    detect_m = float(detect_range_m)
    if detect_rule == "pixels":
        from activescout.sim.visibility import detection_range_m  # the renderer's package

        detect_m = min(detect_m, detection_range_m(intrinsics, target_size_m))
    return detect_m, float(seen_range_m) if seen_range_m else detect_m
