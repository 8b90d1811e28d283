"""One optimiser over all members; a training step draws a bootstrap batch per member."""

from __future__ import annotations

import time

import torch
from torch import nn

from activescout.nerf import losses
from activescout.nerf.buffer import ImageBuffer
from activescout.nerf.config import NerfConfig
from activescout.nerf.occupancy import OccupancyGrid
from activescout.nerf.optim import LazyAdam
from activescout.nerf.renderer import composite
from activescout.nerf.sampler import ray_box, training_intervals


class NonFiniteLossError(RuntimeError):
    """A training step produced NaN or infinity; the step was not applied."""


def grads_finite(params: list[torch.Tensor]) -> bool:
    """Whether every gradient is finite: one sum per gradient, since a NaN or infinity
    anywhere makes its sum non-finite (a norm, or ``clip_grad_norm_``, also rescales
    every gradient: three passes over the tables instead of one)."""
    sums = [p.grad.sum() for p in params if p.grad is not None]
    return bool(torch.isfinite(torch.stack(sums).sum())) if sums else True


class Trainer:
    def __init__(self, fields: nn.ModuleList, occupancy: OccupancyGrid, config: NerfConfig,
                 generator: torch.Generator, device: torch.device) -> None:
        self.fields = fields
        self.occupancy = occupancy
        self.cfg = config
        self.generator = generator
        self.device = device
        tc = config.trainer
        tables = [p for f in fields for p in f.encoding.parameters()]
        others = [p for f in fields for n, p in f.named_parameters()
                  if not n.startswith("encoding.")]
        groups = [{"params": tables, "lr": tc.lr}, {"params": others, "lr": tc.lr_mlp}]
        if tc.lazy_tables:
            self.optimizer: torch.optim.Optimizer = LazyAdam(groups, betas=tc.betas,
                                                             eps=tc.eps)
        else:
            fused = tc.fused_adam and device.type in ("cpu", "cuda")
            self.optimizer = torch.optim.Adam(groups, betas=tc.betas, eps=tc.eps, fused=fused)
        self.params = tables + others
        self.step_count = 0
        self.rgb_ema: float | None = None
        self.depth_ema: float | None = None

    def depth_weight(self) -> float:
        fixed = self.cfg.trainer.depth_weight
        if fixed is not None:
            return float(fixed)
        if not self.rgb_ema or not self.depth_ema:
            return 1.0
        return float(min(max(self.rgb_ema / self.depth_ema, 0.01), 100.0))

    def step(self, buffer: ImageBuffer) -> dict[str, float]:
        tc, sc = self.cfg.trainer, self.cfg.sampler
        self.optimizer.zero_grad(set_to_none=True)
        total = torch.zeros((), device=self.device)
        parts = {"rgb": 0.0, "depth": 0.0, "opacity": 0.0}
        lam = self.depth_weight()
        samples = 0
        for k, field in enumerate(self.fields):
            batch = buffer.sample(k, tc.rays_per_batch, self.generator, tc.recent_images,
                                  tc.recent_fraction)
            if not bool(torch.isfinite(batch["depth"]).all()):
                raise NonFiniteLossError(
                    f"training step {self.step_count + 1}: the image buffer holds NaN or "
                    f"infinite depth; the step was not applied and the model is as it was "
                    f"after step {self.step_count}")
            o, d = batch["origins"], batch["directions"]
            dir_norm = d.norm(dim=-1)
            _, t_far = ray_box(o, d, self.occupancy.lo, self.occupancy.hi)
            t_lo, t_hi, t_s = training_intervals(batch["depth"], dir_norm, t_far, sc,
                                                 self.generator)
            points = o[:, None] + t_s[..., None] * d[:, None]
            sigma, rgb = field(points.reshape(-1, 3))
            samples += points.shape[0] * points.shape[1]
            out = composite(sigma.view(t_s.shape), rgb.view(*t_s.shape, 3), t_lo, t_hi, t_s,
                            dir_norm, field.background_rgb(), with_variance=False)
            l_rgb = losses.rgb_l1(out["rgb"], batch["rgb"])
            l_depth = losses.depth_l1(out["depth"], batch["depth"], buffer.depth_scale_m)
            l_opacity = losses.opacity_l1(out["opacity"], batch["depth"])
            total = total + l_rgb + lam * l_depth + tc.opacity_weight * l_opacity
            parts["rgb"] += float(l_rgb.detach()) / len(self.fields)
            parts["depth"] += float(l_depth.detach()) / len(self.fields)
            parts["opacity"] += float(l_opacity.detach()) / len(self.fields)
        loss = float(total.detach())
        if not torch.isfinite(total):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteLossError(
                f"training step {self.step_count + 1} gave a non-finite loss ({parts}); the "
                f"step was not applied and the model is as it was after step "
                f"{self.step_count}. Check the images and lower the learning rate"
            )
        total.backward()
        if not grads_finite(self.params):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteLossError(
                f"training step {self.step_count + 1} gave non-finite gradients; the step "
                f"was not applied and the model is as it was after step {self.step_count}"
            )
        self.optimizer.step()
        self.step_count += 1
        beta = 0.98
        self.rgb_ema = parts["rgb"] if self.rgb_ema is None else (
            beta * self.rgb_ema + (1 - beta) * parts["rgb"])
        self.depth_ema = parts["depth"] if self.depth_ema is None else (
            beta * self.depth_ema + (1 - beta) * parts["depth"])
        if self.step_count % self.cfg.sampler.occ_update_every == 0:
            self.update_occupancy()
        return {"loss": loss, **parts, "samples": samples, "depth_weight": lam}

    @torch.no_grad()
    def update_occupancy(self) -> None:
        self.occupancy.update(self.max_density, self.cfg.sampler.occ_update_cells,
                              self.generator)

    @torch.no_grad()
    def max_density(self, points: torch.Tensor) -> torch.Tensor:
        """Density of the densest member: a cell is empty only if every member agrees."""
        return torch.stack([f.density(points) for f in self.fields]).amax(0)

    def train(self, buffer: ImageBuffer, steps: int) -> dict[str, float]:
        start = time.perf_counter()
        last: dict[str, float] = {}
        rays = samples = 0
        for _ in range(steps):
            last = self.step(buffer)
            rays += self.cfg.trainer.rays_per_batch * len(self.fields)
            samples += int(last["samples"])
        seconds = time.perf_counter() - start
        return {
            "loss": last.get("loss", float("nan")),
            "rgb_l1": last.get("rgb", float("nan")),
            "depth_l1": last.get("depth", float("nan")),
            "opacity_l1": last.get("opacity", float("nan")),
            "depth_weight": last.get("depth_weight", float("nan")),
            "steps": steps,
            "seconds": seconds,
            "rays_per_s": rays / seconds if seconds > 0 else 0.0,
            "samples_per_s": samples / seconds if seconds > 0 else 0.0,
        }
