"""The scout's online map: an ensemble of radiance fields trained from its RGB-D images.

`NerfEnsemble(scene_box_m, config, device, seed, map_name)` with `observe`, `train`,
`render`, `render_batch`, `density`, `transmittance`, `psnr`, `save` / `load`;
`get_profile("cpu-fast" | "paper" | "tiny")` for its settings. See nerf/README.md.
"""

from activescout.nerf.config import (
    PROFILES,
    EncodingConfig,
    FieldConfig,
    NerfConfig,
    SamplerConfig,
    TrainerConfig,
    get_profile,
)
from activescout.nerf.ensemble import NerfEnsemble, city_scene_box, psnr_db, resolve_device
from activescout.nerf.mixture import add_mixture, mixture_moments
from activescout.nerf.trainer import NonFiniteLossError

__all__ = [
    "PROFILES",
    "EncodingConfig",
    "FieldConfig",
    "NerfConfig",
    "NerfEnsemble",
    "NonFiniteLossError",
    "SamplerConfig",
    "TrainerConfig",
    "add_mixture",
    "city_scene_box",
    "get_profile",
    "mixture_moments",
    "psnr_db",
    "resolve_device",
]
