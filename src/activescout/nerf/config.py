"""Typed configs of the NeRF ensemble and its named profiles (the one place they live).

A profile is a complete :class:`NerfConfig`; ``get_profile(name)`` returns a fresh copy,
and ``dataclasses.replace`` tweaks it. Units are in the names (``_m`` metres,
``_px`` pixels).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from dataclasses import field as _field

from activescout.errors import UserError


@dataclass(frozen=True)
class EncodingConfig:
    """Positional encoding of a point in the scene box.

    ``kind``:
      * ``"planes"`` (CPU default): multi-resolution dense feature planes over (x, y), with
        optional coarse (x, z) and (y, z) planes and a multi-resolution line over z, all
        gathered in one fused kernel. A city is a height field almost everywhere, so the
        xy planes carry footprints and colours and the z features where along the column
        a point lies; see nerf/README.md for the benchmark that picked it.
      * ``"hash"``: the multi-resolution hash grid of Instant-NGP (Mueller et al. 2022),
        all levels gathered in one fused kernel (the paper's encoding).
      * ``"hash-naive"``: the same hash grid written the obvious way (a Python loop over
        levels and corners): the baseline of bench/bench_nerf.py, not for use.
    """

    kind: str = "planes"
    features: int = 8
    # planes: xy resolution goes geometrically from coarsest to finest texel size
    plane_levels: int = 4
    plane_coarsest_m: float = 16.0
    plane_finest_m: float = 2.0
    side_plane_m: float = 8.0  # texel of the (x, z) and (y, z) planes; 0 disables them
    z_levels: int = 4
    z_coarsest_m: float = 16.0
    z_finest_m: float = 1.0
    # hash grid (features per level = ``hash_features``)
    hash_levels: int = 16
    hash_log2_size: int = 19
    hash_features: int = 2
    hash_base_cells: int = 16
    hash_finest_m: float = 1.0
    init_scale: float = 1e-4


@dataclass(frozen=True)
class FieldConfig:
    """Encoding -> MLP (``hidden_layers`` x ``hidden_width``, ReLU) -> density and colour."""

    hidden_width: int = 128
    hidden_layers: int = 2
    # density = exp(raw + bias), per metre: exp(-7) ~ 0.001 /m keeps a fresh model
    # nearly transparent over the hundreds of metres a city ray crosses (a sky ray must
    # come out empty over all of them).
    density_bias: float = -7.0
    density_max_log: float = 6.0
    sort_cell_m: float = 8.0  # evaluate points in this xy-cell order (0: as given)


@dataclass(frozen=True)
class SamplerConfig:
    """Where the field is evaluated along a ray, for training and for rendering."""

    near_m: float = 0.5
    # training (depth is observed): strata tiling [near, surface + margin]
    surface_samples: int = 4  # strata over [d - margin, d + margin]
    free_samples: int = 4  # strata over [near, d - margin]
    surface_margin_m: float = 1.5
    surface_margin_frac: float = 0.01  # margin grows with range (pixel footprint grows)
    # rendering: occupancy grid, coarse pieces -> fine pieces -> samples
    occ_cell_m: float = 4.0
    occ_coarse_factor: int = 4
    coarse_step_m: float = 8.0  # at most half a coarse cell (occ_cell_m * occ_coarse_factor)
    coarse_keep: int = 24
    fine_step_m: float = 1.0
    fine_keep: int = 24
    occ_mark_rays_px: int = 80  # at most this many rays per image side march seen space
    occ_threshold: float = 0.01  # density (1/m) below which an observed cell is empty
    occ_decay: float = 0.9
    occ_update_every: int = 16
    occ_update_cells: int = 65536
    render_chunk_rays: int = 16384


@dataclass(frozen=True)
class TrainerConfig:
    # cpu-fast defaults, picked by bench/bench_nerf.py for PSNR within 30 s of CPU: small
    # batches (more Adam steps per second) and a high table learning rate (a fresh table
    # entry reaches its value in tens of steps, not hundreds); nerf/README.md has figures
    rays_per_batch: int = 1024  # per member and step
    lr: float = 1e-1  # feature tables
    lr_mlp: float = 1e-2  # 3e-2 with lr 1e-1 diverges on philly_cc
    betas: tuple[float, float] = (0.9, 0.99)
    eps: float = 1e-15
    recent_images: int = 10  # the "recent" half of a batch comes from the newest images
    recent_fraction: float = 0.5
    # l1 colour + depth_weight * l1 depth / depth scale; None balances the two terms by
    # the ratio of their running means (the paper tunes them "to similar magnitude").
    depth_weight: float | None = None
    opacity_weight: float = 1.0
    # per member and step, points in seen free space whose log-density above the
    # occupancy threshold is penalised (losses.free_space): training rays sample free
    # space in 4 strata tens of metres long, so the field grows floaters there (19 % of
    # philly_cc's seen cells after a 300-step survey) that the renderer, marching 1 m
    # pieces through every cell the grid calls occupied, adds up (nerf/README.md)
    free_space_points: int = 2048
    free_space_weight: float = 0.3
    # autocast of the MLP: fast with AMX-BF16 / AVX512-BF16 or tensor cores, ~2.9x slower
    # than fp32 where bf16 is emulated; runs set it per machine (with_precision)
    bf16: bool = True
    # tables: Adam on the rows a step touched only (nerf/optim.py LazyAdam; the MLP gets
    # plain Adam from the same optimiser): a little faster on cpu-fast's tables, 1.4x on
    # cpu-fine's, and no less PSNR within 30 s (nerf/README.md). False: torch's Adam
    # over every entry (TableAdam)
    lazy_tables: bool = True
    fused_adam: bool = True  # torch's fused Adam kernel when lazy_tables is False


@dataclass(frozen=True)
class NerfConfig:
    name: str = "cpu-fast"
    members: int = 2
    # training steps after the survey and each planning step. 100 (of 1024 rays) keep a
    # full 40-step episode on philly_cc within the 30 minutes budgeted on this 2-core
    # machine (bench/bench_episode.py --policy nerf-mi; 200 took ~45 min a run with two
    # runs side by side on one core each); the paper trains 4000 (profile paper)
    steps_per_phase: int = 100
    image_px: int = 320  # size of the images a survey captures for this profile
    hfov_deg: float = 90.0
    encoding: EncodingConfig = _field(default_factory=EncodingConfig)
    field: FieldConfig = _field(default_factory=FieldConfig)
    sampler: SamplerConfig = _field(default_factory=SamplerConfig)
    trainer: TrainerConfig = _field(default_factory=TrainerConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NerfConfig:
        parts = {
            "encoding": EncodingConfig,
            "field": FieldConfig,
            "sampler": SamplerConfig,
            "trainer": TrainerConfig,
        }
        kwargs = dict(data)
        for key, sub in parts.items():
            if key in kwargs:
                values = dict(kwargs[key])
                if key == "trainer" and "betas" in values:
                    values["betas"] = tuple(values["betas"])
                kwargs[key] = sub(**values)
        return cls(**kwargs)


def _profiles() -> dict[str, NerfConfig]:
    cpu_fast = NerfConfig()
    paper = NerfConfig(
        name="paper",
        steps_per_phase=4000,
        image_px=320,
        encoding=EncodingConfig(kind="hash"),
        sampler=SamplerConfig(surface_samples=8, free_samples=16, fine_step_m=0.5,
                              fine_keep=48),
        # Instant-NGP's / nerfstudio's optimiser settings (dense Adam over the tables)
        trainer=TrainerConfig(rays_per_batch=4096, lr=1e-2, lr_mlp=3e-3, lazy_tables=False),
    )
    # cpu-fast with 1 m texels on the finest xy plane (a fifth level): 4x the table rows,
    # which lazy Adam keeps at about cpu-fast's cost per step (nerf/README.md, "Measured")
    cpu_fine = NerfConfig(
        name="cpu-fine",
        encoding=EncodingConfig(plane_levels=5, plane_finest_m=1.0),
    )
    tiny = NerfConfig(
        name="tiny",
        steps_per_phase=150,
        image_px=64,
        encoding=EncodingConfig(plane_levels=3, plane_coarsest_m=8.0, plane_finest_m=1.0,
                                side_plane_m=4.0, z_levels=3, z_coarsest_m=8.0,
                                z_finest_m=1.0),
        sampler=SamplerConfig(occ_cell_m=2.0, coarse_step_m=4.0, fine_step_m=0.5,
                              fine_keep=24, surface_margin_m=1.0, occ_update_every=10,
                              occ_update_cells=32768),
        trainer=TrainerConfig(rays_per_batch=1024, recent_images=4, lr=1e-2, lr_mlp=3e-3,
                              lazy_tables=False),
    )
    return {p.name: p for p in (cpu_fast, cpu_fine, paper, tiny)}


PROFILES = _profiles()


def with_precision(cfg: NerfConfig, precision: str) -> NerfConfig:
    """``cfg`` with its MLP in ``precision`` ("fp32" or "bf16", as nerf.precision.resolve
    gives it)."""
    if precision not in ("fp32", "bf16"):
        raise ValueError(f"precision must be fp32 or bf16 here, got {precision!r}")
    return dataclasses.replace(
        cfg, trainer=dataclasses.replace(cfg.trainer, bf16=precision == "bf16"))


def get_profile(name: str) -> NerfConfig:
    """The named profile: ``cpu-fast`` (default on CPU), ``cpu-fine`` (1 m texels:
    sharper at about the same cost per step, 4x the memory), ``paper`` (the paper's
    settings: hash grid, 4000 steps per phase, 320 x 320) or ``tiny`` (unit tests)."""
    if name not in PROFILES:
        raise UserError(f"unknown NeRF profile {name!r}; choose one of {', '.join(PROFILES)}")
    return PROFILES[name]
