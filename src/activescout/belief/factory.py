"""`make_belief`: the one place a scene belief is built from an episode config.

The policy's belief half picks the class: ``gt-*`` plans over the known map (the
simulator's own city, seen through the episode's visibility renders), ``nerf-*`` over an
online NeRF ensemble (its profile, precision, device, seed and training steps per phase
from the config; "0 steps: the profile's" is resolved by :meth:`EpisodeConfig.resolved`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from activescout.belief.base import SceneBelief
from activescout.belief.ground_truth import GroundTruthMap
from activescout.camera import Intrinsics
from activescout.sensing import sensing_ranges_m

if TYPE_CHECKING:  # the NeRF belief needs torch: imported only when one is built
    from activescout.belief.nerf import NerfBelief
    from activescout.episode.config import EpisodeConfig
    from activescout.maps import CityMap
    from activescout.sim import World


def make_belief(config: EpisodeConfig, world: World,
                continues: SceneBelief | None = None) -> SceneBelief:
    """The belief ``config.policy`` plans with, in the episode simulated by ``world``.

    ``continues``: a NeRF belief whose ensemble this one goes on training (the offline
    variant's pretraining flight and the episode after it learn one NeRF, each with its
    own steps per phase)."""
    if not config.uses_nerf:
        return ground_truth_belief(config, world)
    return nerf_belief(config, world.city, continues)


def ground_truth_belief(config: EpisodeConfig, world: World) -> GroundTruthMap:
    """The known map as a ``gt-*`` scout of ``config`` sees it (also the audit of a
    NeRF scout's scores, ``audit_true_map``)."""
    visibility = config.visibility_intrinsics(world.visibility_intrinsics)
    return GroundTruthMap(world, visibility, config.n_yaws, sees=config.planner_sees)


def nerf_belief(config: EpisodeConfig, city: CityMap,
                continues: SceneBelief | None = None) -> NerfBelief:
    """The NeRF belief of a ``nerf-*`` config over ``city`` (a new ensemble unless it
    ``continues`` another NeRF belief's)."""
    from activescout.belief.nerf import NerfBelief

    resolved = config.resolved()
    if continues is None:
        nerf = _ensemble(config, city, resolved.precision)
    elif isinstance(continues, NerfBelief):
        nerf = continues.nerf
    else:
        raise TypeError(f"a NeRF belief continues a NeRF belief, not {type(continues).__name__}")
    _, seen_range_m = sensing_ranges_m(
        config.detect_rule,
        config.detect_range_m,
        config.seen_range_m,
        config.camera_intrinsics,
        city.scene.target_size_m,
    )
    return NerfBelief(
        nerf,
        city.scene,
        city.grid,
        resolved.nerf_steps,
        Intrinsics(config.scoring_px, config.scoring_px, config.hfov_deg),
        config.n_yaws,
        snapshot_intrinsics=Intrinsics(config.nerf_render_px, config.nerf_render_px,
                                       config.hfov_deg),
        detection_range_m=seen_range_m,
        visibility=config.visibility,
        occluders=config.nerf_occluders,
        ground=config.nerf_ground,
        psnr_pixels=config.psnr_pixels,
        cell_altitude_m=config.cell_altitude_m,
    )


def _ensemble(config: EpisodeConfig, city: CityMap, precision: str):
    import torch

    from activescout.nerf import NerfEnsemble, city_scene_box, get_profile
    from activescout.nerf.config import with_precision

    device = config.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    profile = with_precision(get_profile(config.nerf_profile), precision)
    return NerfEnsemble(
        city_scene_box(city), profile, device=device, seed=config.seed, map_name=city.name
    )
