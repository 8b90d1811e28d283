"""The scout's online map: an ensemble of radiance fields trained from its RGB-D images.

`NerfEnsemble(scene_box_m, config, device, seed, map_name)` with `observe`, `train`,
`render`, `render_batch`, `density`, `transmittance`, `psnr`, `save` / `load`;
`get_profile("cpu-fast" | "paper" | "tiny")` for its settings. See nerf/README.md.
The names below load their module on first use: the settings (`nerf.config`) and the
CPU checks (`nerf.precision`) are read without importing torch.
"""

from activescout._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(globals(), {
    "config": ["PROFILES", "EncodingConfig", "FieldConfig", "NerfConfig", "SamplerConfig",
               "TrainerConfig", "get_profile"],
    "ensemble": ["NerfEnsemble", "city_scene_box", "psnr_db", "resolve_device"],
    "mixture": ["add_mixture", "mixture_moments"],
    "trainer": ["NonFiniteLossError"],
})
