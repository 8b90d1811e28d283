"""The radiance field of one ensemble member: encoding -> MLP -> (density, colour)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from activescout.nerf.config import EncodingConfig, FieldConfig
from activescout.nerf.encoding import make_encoding


class Field(nn.Module):
    """``forward(points_m) -> (density (N,) per metre, rgb (N, 3) in [0, 1])``.

    One MLP for both outputs, as in the paper (2 hidden layers of 128). Colour does not
    depend on the view direction: the city's materials are flat-shaded and diffuse.
    """

    def __init__(self, lo_m: np.ndarray, hi_m: np.ndarray, enc: EncodingConfig,
                 cfg: FieldConfig, generator: torch.Generator, bf16: bool = True) -> None:
        super().__init__()
        self.encoding = make_encoding(lo_m, hi_m, enc, generator)
        layers: list[nn.Module] = []
        width = self.encoding.out_dim
        for _ in range(cfg.hidden_layers):
            layers += [nn.Linear(width, cfg.hidden_width), nn.ReLU()]
            width = cfg.hidden_width
        layers.append(nn.Linear(width, 4))
        self.mlp = nn.Sequential(*layers)
        _init_mlp(self.mlp, generator)
        self.cfg = cfg
        self.bf16 = bf16
        # the colour of rays that leave the box (sky), learned
        self.background = nn.Parameter(torch.zeros(3))

    def forward(self, points_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw = self._raw(points_m)
        return self._density(raw[:, 0]), torch.sigmoid(raw[:, 1:])

    def density(self, points_m: torch.Tensor) -> torch.Tensor:
        return self._density(self._raw(points_m)[:, 0])

    def background_rgb(self) -> torch.Tensor:
        return torch.sigmoid(self.background)

    def _raw(self, points_m: torch.Tensor) -> torch.Tensor:
        if self.cfg.sort_cell_m > 0 and len(points_m) > 4096:
            # gather and scatter of the tables are memory-bound: visiting the points in
            # spatial order keeps the rows they touch in cache (~1.4x per step on an
            # AMX-BF16 Xeon, docs/performance.md)
            order = self._spatial_order(points_m)
            raw = self._raw_unsorted(points_m[order])
            return torch.empty_like(raw).index_copy_(0, order, raw)
        return self._raw_unsorted(points_m)

    def _spatial_order(self, points_m: torch.Tensor) -> torch.Tensor:
        rel = self.encoding.local(points_m.detach()) / self.cfg.sort_cell_m
        cols = int(float(self.encoding.hi_m[0] - self.encoding.lo_m[0]) / self.cfg.sort_cell_m) + 1
        key = rel[:, 1].long() * cols + rel[:, 0].long()
        return torch.argsort(key)

    def _raw_unsorted(self, points_m: torch.Tensor) -> torch.Tensor:
        feats = self.encoding(points_m)
        device_type = points_m.device.type
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=self.bf16):
            raw = self.mlp(feats)
        return raw.float()

    def _density(self, raw: torch.Tensor) -> torch.Tensor:
        return torch.exp(torch.clamp(raw + self.cfg.density_bias, max=self.cfg.density_max_log))


def _init_mlp(mlp: nn.Sequential, generator: torch.Generator) -> None:
    """Kaiming-uniform from the member's own generator, so members start apart."""
    for layer in mlp:
        if isinstance(layer, nn.Linear):
            bound = float(np.sqrt(6.0 / layer.in_features))
            with torch.no_grad():
                layer.weight.copy_((torch.rand(layer.weight.shape, generator=generator) * 2 - 1)
                                   * bound)
                layer.bias.zero_()
